//! Closed-loop flight tests of the simulated world: hover trim, tracking, disturbance
//! rejection, determinism. Each flies a few to ~40 simulated seconds.

use hil::scenario::Scenario;
use hil::sim::{Sim, StepOutput};
use hil::trajectory::Phase;
use nalgebra::Vector3;

fn truth() -> hil::truth::TruthVehicle {
    hil::truth::TruthVehicle::hexa_guarded().unwrap()
}

fn sim(toml: &str) -> Sim {
    let s = Scenario::from_toml_str(toml, "test.toml").unwrap();
    Sim::new(&s, &truth(), None).unwrap()
}

const HEAD: &str = "name = \"test\"\ntruth_vehicle = \"hil/vehicles/hexa_guarded.toml\"\nconfig = \"config/hexarotor.toml\"\nseed = 3\n";

fn hover(extra: &str, duration: f64) -> String {
    format!(
        "{HEAD}{extra}\n[trajectory]\naltitude = 1.5\n[[trajectory.execute]]\nkind = \"hover\"\nposition = [0.0, 0.0]\nduration = {duration}\n"
    )
}

/// Runs until the first step in `Execute(0)`, returns the time execution began.
fn run_to_execution(sim: &mut Sim) -> f64 {
    while sim.phase() != Phase::Execute(0) {
        assert!(sim.time() < 60.0, "never reached the execution");
        sim.step();
    }
    sim.time()
}

fn collect(sim: &mut Sim, seconds: f64) -> Vec<StepOutput> {
    let t_end = sim.time() + seconds;
    let mut v = Vec::new();
    sim.run_until(t_end, |o| v.push(*o));
    v
}

#[test]
fn hover_thrust_balances_weight_despite_thrust_curve_error() {
    for scale in [1.0, 0.9] {
        let mut s = sim(&hover(&format!("[truth]\nthrust_scale = {scale}\n"), 30.0));
        run_to_execution(&mut s);
        collect(&mut s, 15.0);
        let tail = collect(&mut s, 3.0);
        let m = s.params().mass;
        let g = s.params().gravity;
        let thrust = tail.iter().map(|o| o.truth.thrust_total).sum::<f64>() / tail.len() as f64;
        eprintln!(
            "hover scale {scale}: thrust/weight−1 = {:.2e}, max pos err {:.4} m",
            thrust / (m * g) - 1.0,
            tail.iter()
                .map(|o| (o.truth.p_w - Vector3::new(0.0, 0.0, -1.5)).norm())
                .fold(0.0, f64::max)
        );
        assert!(
            (thrust - m * g).abs() < 0.01 * m * g,
            "scale {scale}: thrust {thrust} vs weight {}",
            m * g
        );
        let pos_err = tail
            .iter()
            .map(|o| (o.truth.p_w - Vector3::new(0.0, 0.0, -1.5)).norm())
            .fold(0.0, f64::max);
        assert!(pos_err < 0.02, "scale {scale}: hover error {pos_err}");
        // The controller believes in the config's curve: with 10 % less real thrust it
        // must command a higher throttle than the nominal hover throttle.
        let u = tail.last().unwrap().motors.throttle[0];
        let u_nominal = hil::motor::thrust_curve_inverse(m * g / 33.0, 0.5);
        if scale < 1.0 {
            assert!(u > u_nominal + 0.02, "throttle {u} vs nominal {u_nominal}");
        } else {
            assert!(
                (u - u_nominal).abs() < 0.01,
                "throttle {u} vs nominal {u_nominal}"
            );
        }
    }
}

#[test]
fn circle_at_3_mps_tracks_within_bounds() {
    let toml = format!(
        "{HEAD}[trajectory]\naltitude = 1.5\n[[trajectory.execute]]\nkind = \"circle\"\ncenter = [0.0, 0.0]\nradius = 3.0\nspeeds = [3.0]\nlaps = 3.0\n"
    );
    let mut s = sim(&toml);
    run_to_execution(&mut s);
    // Skip the speed ramp and the first lap, then measure over two laps.
    collect(&mut s, 9.0);
    let run = collect(&mut s, 12.0);
    let mut radial_max = 0.0f64;
    let mut alt_max = 0.0f64;
    let mut speed_err_max = 0.0f64;
    for o in &run {
        assert_eq!(o.truth.phase, Phase::Execute(0));
        let p = o.truth.p_w;
        radial_max = radial_max.max(((p.x * p.x + p.y * p.y).sqrt() - 3.0).abs());
        alt_max = alt_max.max((p.z + 1.5).abs());
        let vh = (o.truth.v_w.x.powi(2) + o.truth.v_w.y.powi(2)).sqrt();
        speed_err_max = speed_err_max.max((vh - 3.0).abs());
    }
    eprintln!("circle 3 m/s: radial {radial_max:.3} alt {alt_max:.3} speed {speed_err_max:.3}");
    assert!(radial_max < 0.3, "radial error {radial_max}");
    assert!(alt_max < 0.1, "altitude error {alt_max}");
    assert!(speed_err_max < 0.3, "speed error {speed_err_max}");
}

#[test]
fn line_tracks_and_arrives() {
    let toml = format!(
        "{HEAD}[trajectory]\naltitude = 2.0\n[[trajectory.execute]]\nkind = \"line\"\nfrom = [-5.0, -4.0]\nto = [5.0, 4.0]\nmax_speed = 4.0\nmax_accel = 2.0\n"
    );
    let mut s = sim(&toml);
    run_to_execution(&mut s);
    let a = Vector3::new(-5.0, -4.0, -2.0);
    let b = Vector3::new(5.0, 4.0, -2.0);
    let dir = (b - a).normalize();
    let mut cross_max = 0.0f64;
    let mut speed_max = 0.0f64;
    let mut lag_max = 0.0f64;
    while s.phase() == Phase::Execute(0) {
        let o = s.step();
        let d = o.truth.p_w - a;
        cross_max = cross_max.max((d - dir * d.dot(&dir)).norm());
        speed_max = speed_max.max(o.truth.v_w.norm());
        lag_max = lag_max.max((o.truth.p_w - o.truth.reference.p_w).norm());
    }
    eprintln!("line: cross {cross_max:.3} lag {lag_max:.3} peak {speed_max:.3}");
    assert!(cross_max < 0.1, "cross-track error {cross_max}");
    assert!(lag_max < 0.3, "tracking error {lag_max}");
    assert!((speed_max - 4.0).abs() < 0.3, "peak speed {speed_max}");
    // Came to rest at the end point (the next phase starts there).
    collect(&mut s, 1.0);
    assert!((s.truth().p_w - b).norm() < 0.1 || s.phase() != Phase::Execute(0));
}

#[test]
fn holds_position_under_a_4_newton_pull() {
    let extra = "[[touch]]\nkind = \"ramp\"\ndirection_ned = [0.0, 1.0, 0.0]\nstart = 10.0\nduration = 5.0\nmagnitude = 4.0\n";
    let mut s = sim(&hover(extra, 40.0));
    run_to_execution(&mut s);
    assert!(s.time() < 10.0, "execution must start before the pull");
    let hold = Vector3::new(0.0, 0.0, -1.5);
    let left = 25.0 - s.time();
    let during = collect(&mut s, left);
    let worst = during
        .iter()
        .map(|o| (o.truth.p_w - hold).norm())
        .fold(0.0, f64::max);
    let steady = collect(&mut s, 3.0);
    let steady_err = steady
        .iter()
        .map(|o| (o.truth.p_w - hold).norm())
        .fold(0.0, f64::max);
    assert!((steady[0].truth.f_touch_w - Vector3::new(0.0, 4.0, 0.0)).norm() < 1e-12);
    eprintln!("pull: worst {worst:.3} steady {steady_err:.4}");
    assert!(worst < 0.5, "worst excursion {worst}");
    assert!(steady_err < 0.05, "steady error {steady_err}");
}

#[test]
fn holds_position_in_a_blower_jet() {
    // A blower 4 m west of the hover point, blowing east: 60 m/s · 6 · 0.04 / 4 = 3.6 m/s.
    let extra = "[[wind]]\nkind = \"blower\"\nposition_ned = [0.0, -4.0, -1.5]\ndirection_ned = [0.0, 1.0, 0.0]\nexit_speed = 60.0\nnozzle_diameter = 0.04\non = [[12.0, 1000.0]]\n";
    let mut s = sim(&hover(extra, 40.0));
    run_to_execution(&mut s);
    let hold = Vector3::new(0.0, 0.0, -1.5);
    let w = s.wind_field().velocity_w(&hold, 20.0);
    assert!(
        (w.norm() - 3.6).abs() < 0.01,
        "blower at the vehicle: {w:?}"
    );
    let left = 24.0 - s.time();
    collect(&mut s, left);
    let steady = collect(&mut s, 3.0);
    let mut err = 0.0f64;
    let mut wind = 0.0;
    let mut drag = Vector3::zeros();
    for o in &steady {
        err = err.max((o.truth.p_w - hold).norm());
        wind += o.truth.v_wind_w.norm() / steady.len() as f64;
        drag += o.truth.f_drag_w / steady.len() as f64;
    }
    eprintln!("blower: steady err {err:.4} wind {wind:.3} drag {drag:?}");
    assert!(err < 0.05, "steady error {err}");
    assert!((wind - 3.6).abs() < 0.05, "wind at CoM {wind}");
    // The lumped model at the CoM's 3.6 m/s would give isotropic 0.2·3.6 + 0.07·3.6² =
    // 1.627 N plus rotor drag 0.01 · 12.85 · 3.6 ≈ 0.46 N = 2.09 N east. The jet (half-width
    // 0.4 m at 4 m from the nozzle) is narrower than the frame: the four rotors 0.22 m off
    // its axis see ~82 % of the centreline speed, so the distributed truth (40 % of the
    // isotropic drag on the central body, 10 % on each rotor unit, rotor drag per rotor)
    // is about 1.84 N, still pushing east.
    assert!(drag.y > 1.75 && drag.y < 1.95, "drag {drag:?}");
    assert!(drag.x.abs() < 0.02 && drag.z.abs() < 0.1, "drag {drag:?}");
}

#[test]
fn full_flight_lands_home_and_finishes() {
    let mut s = sim(&hover("", 3.0));
    let mut phases = Vec::new();
    while !s.finished() {
        let o = s.step();
        if phases.last() != Some(&o.truth.phase) {
            phases.push(o.truth.phase);
        }
        assert!(s.time() < 60.0);
    }
    assert_eq!(
        phases,
        vec![
            Phase::Idle,
            Phase::Takeoff,
            Phase::Execute(0),
            Phase::Return,
            Phase::Land,
            Phase::Landed
        ]
    );
    let t = s.truth();
    assert!(t.on_ground);
    assert!(t.p_w.norm() < 0.05, "landed at {:?}", t.p_w);
    assert!(s.motors().throttle.iter().all(|u| *u == 0.0));
}

fn turbulent() -> String {
    hover(
        "[[wind]]\nkind = \"dryden\"\nsigma = [0.5, 0.5, 0.3]\nscale_length = [10.0, 10.0, 3.0]\n",
        5.0,
    )
}

#[test]
fn same_seed_is_bit_identical_other_seed_differs() {
    let scenario = Scenario::from_toml_str(&turbulent(), "t.toml").unwrap();
    let run = |seed: Option<u64>| {
        let mut s = Sim::new(&scenario, &truth(), seed).unwrap();
        let mut v = Vec::new();
        s.run_until(8.0, |o| v.push(*o));
        v
    };
    let a = run(None);
    let b = run(None);
    let c = run(Some(4));
    assert_eq!(a.len(), 8000);
    assert!(a == b, "same seed must give identical outputs");
    let differ = a.iter().zip(&c).filter(|(x, y)| x.truth != y.truth).count();
    assert!(
        differ > 1000,
        "another seed must change the flight ({differ} steps differ)"
    );
}

#[test]
fn sensor_rates_and_imu_reads_specific_force() {
    let mut s = sim(&hover("", 5.0));
    let out = collect(&mut s, 10.0);
    let n_imu = out.iter().filter(|o| o.imu.is_some()).count();
    let n_odo = out.iter().filter(|o| o.odometry.is_some()).count();
    assert_eq!(n_imu, 2000);
    assert_eq!(n_odo, 1000);
    // On the ground (first second) the accelerometer reads −g on z (plus noise and bias).
    let ground: Vec<_> = out.iter().take(900).filter_map(|o| o.imu).collect();
    let mean_z = ground.iter().map(|i| i.accel_b.z).sum::<f64>() / ground.len() as f64;
    assert!((mean_z + 9.80665).abs() < 0.15, "{mean_z}");
    // Odometry describes the truth 10 ms earlier.
    for (k, o) in out.iter().enumerate() {
        if let Some(od) = o.odometry {
            if k > 20 {
                let then = &out[k - 10].truth;
                assert!((od.state.t - then.t).abs() < 1e-9);
                assert!((od.state.p_w - then.p_w).norm() < 0.02);
            }
        }
    }
}

#[test]
fn whiskers_see_the_blower_at_their_own_locations() {
    let extra = "[[wind]]\nkind = \"blower\"\nposition_ned = [0.0, -4.0, -1.5]\ndirection_ned = [0.0, 1.0, 0.0]\nexit_speed = 60.0\nnozzle_diameter = 0.04\nspread = 0.3\non = [[12.0, 1000.0]]\n";
    let mut s = sim(&hover(extra, 40.0));
    let n_sensors = s.whisker_readings().len();
    assert_eq!(n_sensors, 4);
    run_to_execution(&mut s);
    // Before the blower: hovering in still air, only propeller wash and noise.
    let still: Vec<f64> = s
        .whisker_readings()
        .iter()
        .map(|w| w.v_air_no_wash_s.norm())
        .collect();
    assert!(
        still.iter().all(|v| *v < 0.05),
        "still air at the sensors: {still:?}"
    );
    let left = 20.0 - s.time();
    let mut due = 0;
    s.run_until(s.time() + left, |o| due += o.whiskers_due as usize);
    let t0 = s.time();
    // 50 Hz publication.
    assert!(
        (due as f64 - 50.0 * left).abs() <= 1.0,
        "{due} publications in {left} s"
    );
    let tr = *s.truth();
    for (i, w) in s.whisker_readings().iter().enumerate() {
        let sensor = &s.whisker_array().unwrap().sensors()[i];
        // What the array saw without wash, back in body axes, is the body airflow up to
        // the jet's variation across the airframe (sensors sit up to 0.44 m from the CoM).
        let v_b = sensor.q_bs * w.v_air_no_wash_s;
        let p = tr.p_w + tr.q_bw * sensor.r_fins_b;
        let v_expected_b = tr.q_bw.inverse() * (s.wind_field().velocity_w(&p, t0) - tr.v_w)
            - tr.omega_b.cross(&sensor.r_fins_b);
        assert!(
            (v_b - v_expected_b).norm() < 1e-6,
            "sensor {i}: {v_b:?} vs {v_expected_b:?}"
        );
        // A wide (diffuser) jet: within 0.45 m of the axis it keeps > 90 % of its speed.
        assert!(
            (v_b - tr.v_air_b).norm() < 0.4,
            "sensor {i}: {v_b:?} vs CoM {:?}",
            tr.v_air_b
        );
    }
    // The front guard whisker's rod is along x_B; the 3.6 m/s east wind is transverse to it
    // and deflects it by about c v² = 0.016 · 3.6² ≈ 0.2 rad.
    let th = s.whisker_readings()[1].theta.norm();
    assert!(th > 0.12 && th < 0.3, "front whisker deflection {th}");
}
