//! Tests of the whisker truth physics: numbers against independent derivations.

use super::physics::{self, MagnetGeometry};
use super::*;
use crate::truth::TruthVehicle;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use std::f64::consts::PI;

const G: f64 = 9.80665;

fn config() -> TruthVehicle {
    TruthVehicle::hexa_guarded().unwrap()
}

/// Truth without any randomness or nuisance: no noise, no offsets, no Earth field, no
/// corruption, no wash.
fn clean() -> WhiskerTruthParams {
    WhiskerTruthParams {
        noise_ut: 0.0,
        rest_offset_sigma_rad: 0.0,
        chip_misalignment_sigma_rad: 0.0,
        corruption_probability: 0.0,
        earth_field_ned_ut: [0.0; 3],
        prop_wash_gain: 0.0,
        ..Default::default()
    }
}

struct World {
    q_wb: UnitQuaternion<f64>,
    v_w: Vector3<f64>,
    omega_b: Vector3<f64>,
    omega_dot_b: Vector3<f64>,
    a_w: Vector3<f64>,
    gravity_w: Vector3<f64>,
    thrust: Vec<f64>,
    wind: Vec<Vector3<f64>>,
}

impl World {
    /// At rest, no gravity (isolates the aerodynamics), no thrust, no wind.
    fn still(n_sensors: usize) -> Self {
        Self {
            q_wb: UnitQuaternion::identity(),
            v_w: Vector3::zeros(),
            omega_b: Vector3::zeros(),
            omega_dot_b: Vector3::zeros(),
            a_w: Vector3::zeros(),
            gravity_w: Vector3::zeros(),
            thrust: vec![0.0; 6],
            wind: vec![Vector3::zeros(); n_sensors],
        }
    }
    fn inputs(&self) -> WhiskerInputs<'_> {
        WhiskerInputs {
            q_wb: self.q_wb,
            v_w: self.v_w,
            omega_b: self.omega_b,
            omega_dot_b: self.omega_dot_b,
            a_w: self.a_w,
            gravity_w: self.gravity_w,
            rotor_thrust: &self.thrust,
            wind_at_sensor_w: &self.wind,
        }
    }
}

/// Steps the array for `seconds` at 1 ms and returns the last outputs.
fn run(arr: &mut WhiskerArray, w: &World, seconds: f64) -> Vec<WhiskerTruth> {
    let n = (seconds / 1e-3).round() as usize;
    for _ in 0..n {
        arr.step(1e-3, &w.inputs()).unwrap();
    }
    arr.last().to_vec()
}

/// Wind in NED that gives the airflow `v_s` in S at sensor `i` of a still, level vehicle.
fn wind_for(arr: &WhiskerArray, i: usize, v_s: Vector3<f64>) -> Vector3<f64> {
    arr.sensors()[i].q_bs * v_s
}

#[test]
fn static_deflection_follows_the_quadratic_law_with_the_papers_signs() {
    let cfg = config();
    // Isotropic fins first: θ ≈ c |v| [−v_y, v_x] (eq:whisker_measurement), with the
    // finite-angle correction cos θ of the tilted rod, here ≤ 1.6 %.
    let p = WhiskerTruthParams {
        fin_anisotropy: 0.0,
        ..clean()
    };
    for sensor in 0..cfg.whiskers.len() {
        let c = cfg.whiskers[sensor].coeff;
        for (dir, speed) in [
            (Vector3::x(), 1.0),
            (Vector3::x(), 2.0),
            (Vector3::x(), 3.0),
            (-Vector3::x(), 2.0),
            (Vector3::y(), 2.0),
            (-Vector3::y(), 3.0),
        ] {
            let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
            let mut w = World::still(arr.len());
            let v_s: Vector3<f64> = dir * speed;
            w.wind[sensor] = wind_for(&arr, sensor, v_s);
            let out = run(&mut arr, &w, 1.0);
            let th = out[sensor].theta;
            let expect = Vector2::new(-v_s.y, v_s.x) * (c * speed);
            assert!(
                (th - expect).norm() <= 0.03 * expect.norm(),
                "sensor {sensor} v_s {v_s:?}: θ {th:?} vs {expect:?}"
            );
            // Signs as the paper: +x_S airflow → θy > 0, +y_S airflow → θx < 0.
            if v_s.x != 0.0 {
                assert_eq!(th.y.signum(), v_s.x.signum());
                assert!(th.x.abs() < 1e-9 * th.y.abs().max(1.0) + 1e-12);
            } else {
                assert_eq!(th.x.signum(), -v_s.y.signum());
                assert!(th.y.abs() < 1e-12 + 1e-9 * th.x.abs());
            }
            // The exact static solution of the tilted rod: k θ = l K |v|² cos θ.
            let mut t = c * speed * speed;
            for _ in 0..50 {
                t = c * speed * speed * t.cos();
            }
            assert!(
                (th.norm() - t).abs() < 1e-6,
                "sensor {sensor}: |θ| {} vs exact {t}",
                th.norm()
            );
            // No deflection in the other sensors (no wind there).
            for (j, o) in out.iter().enumerate() {
                if j != sensor {
                    assert!(o.theta.norm() < 1e-12);
                }
            }
        }
    }
}

#[test]
fn fin_alignment_changes_the_deflection_as_configured() {
    let cfg = config();
    let a = 0.025;
    let p = WhiskerTruthParams {
        fin_anisotropy: a,
        ..clean()
    };
    let mut res = Vec::new();
    // Aligned with a fin (ψ = 0, 45°) and most misaligned (22.5°, 67.5°).
    for psi_deg in [0.0_f64, 22.5, 45.0, 67.5] {
        let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
        let mut w = World::still(arr.len());
        let psi = psi_deg.to_radians();
        let speed = 1.5;
        let v_s = Vector3::new(psi.cos(), psi.sin(), 0.0) * speed;
        w.wind[0] = wind_for(&arr, 0, v_s);
        let th = run(&mut arr, &w, 1.0)[0].theta;
        // The deflection stays along the airflow (the 8-fold tensor is isotropic).
        let along = Vector2::new(-v_s.y, v_s.x).normalize();
        assert!((th.normalize() - along).norm() < 1e-9);
        res.push(th.norm() / (cfg.whiskers[0].coeff * speed * speed));
    }
    // Quadratic law within a few % in every direction.
    for r in &res {
        assert!((r - 1.0).abs() < 0.04, "{res:?}");
    }
    let aligned = (res[0] + res[2]) / 2.0;
    let misaligned = (res[1] + res[3]) / 2.0;
    let ratio = aligned / misaligned;
    // (1 + a)/(1 − a) = 1.0513 for a = 0.025 (small-angle; the cos θ correction is
    // slightly different in the two cases, < 0.1 %).
    assert!((ratio - (1.0 + a) / (1.0 - a)).abs() < 1e-3, "{ratio}");
    assert!((res[0] - res[2]).abs() < 1e-9, "8-fold symmetry: {res:?}");
}

#[test]
fn dipole_read_out_recovers_the_rod_angles_to_first_order() {
    let p = WhiskerTruthParams::default();
    for polarity in [1.0, -1.0] {
        let m = MagnetGeometry {
            moment: p.magnet_moment,
            polarity,
            pivot_offset: p.magnet_pivot_offset,
            chip_distance: p.magnet_chip_distance,
        };
        assert!((m.first_order_gain() - 1.0).abs() < 1e-12);
        // Chip frame: S turned by 180° about z (no misalignment).
        let r_sc = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), PI);
        let read = |th: Vector2<f64>| {
            physics::theta_from_field(&(r_sc.inverse() * m.field_s(&th)), polarity)
        };
        // At rest: b = (0, 0, b_z), b_z > 0 for north up (after the polarity factor).
        let b0 = r_sc.inverse() * m.field_s(&Vector2::zeros());
        assert!(b0.x.abs() < 1e-15 && b0.y.abs() < 1e-15);
        assert!(
            b0.z * polarity > 2e-3 && b0.z * polarity < 7.9e-3,
            "{b0:?} T"
        );
        // First order: the Jacobian of the read-out at 0 is the identity.
        let h = 1e-6;
        for k in 0..2 {
            let mut e = Vector2::zeros();
            e[k] = h;
            let jac = (read(e) - read(-e)) / (2.0 * h);
            let mut id = Vector2::zeros();
            id[k] = 1.0;
            assert!((jac - id).norm() < 1e-6, "{jac:?}");
        }
        // 0.05 rad in eight directions: within 2 %.
        for j in 0..8 {
            let az = j as f64 * PI / 4.0 + 0.1;
            let th = Vector2::new(az.cos(), az.sin()) * 0.05;
            let got = read(th);
            assert!((got - th).norm() < 0.02 * 0.05, "{th:?} -> {got:?}");
        }
        // 0.4 rad about y: the deviation the planar dipole geometry predicts, derived
        // here independently in scalar form.
        let t: f64 = 0.4;
        let (e, d) = (p.magnet_pivot_offset, p.magnet_chip_distance);
        let (rx, rz) = (e * t.sin(), e * t.cos() - e - d);
        let r2 = rx * rx + rz * rz;
        let mr = t.sin() * rx + t.cos() * rz;
        let bx = 3.0 * mr * rx / r2 - t.sin();
        let bz = 3.0 * mr * rz / r2 - t.cos();
        let predicted = (-bx / bz).atan(); // the chip's x is −x_S
        let got = read(Vector2::new(0.0, t));
        assert!(
            (got.y - predicted).abs() < 1e-12,
            "{} vs {predicted}",
            got.y
        );
        assert!(got.x.abs() < 1e-12);
        let rel = got.y / t - 1.0;
        assert!(rel > 0.01 && rel < 0.05, "deviation at 0.4 rad: {rel}");
    }
}

#[test]
fn every_sensor_reads_its_own_deflection_through_its_chip() {
    // Full chain on all four sensors (one south-up): airflow → rod → field at the chip
    // → eq:from_b_to_theta gives the rod angle back (dipole only, no nuisances).
    let cfg = config();
    let mut arr = WhiskerArray::new(&cfg, &clean(), 3).unwrap();
    let mut w = World::still(arr.len());
    for i in 0..arr.len() {
        w.wind[i] = wind_for(&arr, i, Vector3::new(1.0, -1.2, 0.3));
    }
    let out = arr.settle(&w.inputs()).unwrap().to_vec();
    for (i, o) in out.iter().enumerate() {
        let pol = arr.sensors()[i].polarity;
        let th = physics::theta_from_field(&o.b_chip_clean_ut, pol);
        assert!(o.theta.norm() > 0.02);
        assert!(
            (th - o.theta).norm() < 0.02 * o.theta.norm(),
            "{i}: {th:?} vs {:?}",
            o.theta
        );
        assert_eq!(o.b_chip_ut, o.b_chip_clean_ut);
    }
    assert_eq!(arr.sensors()[2].polarity, -1.0);
}

#[test]
fn settle_agrees_with_the_dynamics() {
    let cfg = config();
    let p = clean();
    let mut a = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut b = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(a.len());
    w.gravity_w = Vector3::new(0.0, 0.0, G);
    w.v_w = Vector3::new(2.0, -1.0, 0.5);
    w.q_wb = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
    let sa = a.settle(&w.inputs()).unwrap().to_vec();
    let sb = run(&mut b, &w, 1.5);
    for (x, y) in sa.iter().zip(&sb) {
        assert!(
            (x.theta - y.theta).norm() < 1e-7,
            "{:?} vs {:?}",
            x.theta,
            y.theta
        );
    }
}

/// Damped natural frequency and damping ratio from the free oscillation `x(t)` about 0.
fn measure_oscillation(xs: &[f64], dt: f64) -> (f64, f64) {
    // Zero crossings, linearly interpolated.
    let mut zc = Vec::new();
    for k in 1..xs.len() {
        if xs[k - 1] != 0.0 && xs[k - 1].signum() != xs[k].signum() {
            let f = xs[k - 1] / (xs[k - 1] - xs[k]);
            zc.push((k as f64 - 1.0 + f) * dt);
        }
    }
    assert!(zc.len() >= 6, "too few crossings: {}", zc.len());
    let n = zc.len() - 1;
    let period = 2.0 * (zc[n] - zc[0]) / n as f64;
    // Peaks of |x| between crossings (parabolic refinement), log decrement per half cycle.
    let mut peaks = Vec::new();
    for k in 1..xs.len() - 1 {
        if xs[k].abs() > xs[k - 1].abs() && xs[k].abs() >= xs[k + 1].abs() {
            let (a, b, c) = (xs[k - 1].abs(), xs[k].abs(), xs[k + 1].abs());
            let den = a - 2.0 * b + c;
            let peak = if den != 0.0 {
                b - (a - c) * (a - c) / (8.0 * den)
            } else {
                b
            };
            peaks.push(peak);
        }
    }
    assert!(peaks.len() >= 6);
    let m = 6.min(peaks.len() - 1);
    let delta_half = (peaks[0] / peaks[m]).ln() / m as f64; // per half period
    let delta = 2.0 * delta_half;
    let zeta = delta / (4.0 * PI * PI + delta * delta).sqrt();
    let wd = 2.0 * PI / period;
    (wd / (1.0 - zeta * zeta).sqrt(), zeta)
}

#[test]
fn step_response_has_the_configured_frequency_and_damping() {
    let cfg = config();
    for (f_n, zeta) in [(20.0, 0.12), (25.0, 0.05), (15.0, 0.2)] {
        let p = WhiskerTruthParams {
            natural_frequency_hz: f_n,
            damping_ratio: zeta,
            ..clean()
        };
        let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
        let mut w = World::still(arr.len());
        // Held at 1 mrad by the airflow, then the airflow stops (a step in the input).
        // Small, because the fins' own aerodynamic damping grows with the tip speed
        // (≈ 0.3 ζ at 0.05 rad, < 1 % of ζ at 1 mrad): ζ is the structural value.
        let v = (0.001 / cfg.whiskers[1].coeff).sqrt();
        w.wind[1] = wind_for(&arr, 1, Vector3::x() * v);
        arr.settle(&w.inputs()).unwrap();
        w.wind[1] = Vector3::zeros();
        let dt = 1e-3;
        let xs: Vec<f64> = (0..600)
            .map(|_| arr.step(dt, &w.inputs()).unwrap()[1].theta.y)
            .collect();
        assert!((xs[0] - 0.001).abs() < 3e-4);
        let (wn, z) = measure_oscillation(&xs, dt);
        let wn_cfg = 2.0 * PI * f_n;
        assert!(
            (wn / wn_cfg - 1.0).abs() < 0.05,
            "f_n {f_n}: ω_n {wn} vs {wn_cfg}"
        );
        assert!((z / zeta - 1.0).abs() < 0.05, "ζ {z} vs {zeta}");
    }
}

#[test]
fn base_acceleration_deflects_by_the_expected_static_angle() {
    let cfg = config();
    let p = clean();
    // Independent of the code's numbers: the rod's mass moment and inertia from the
    // parameters, k = I ω_n².
    let l = p.rod_length;
    let ms = p.fin_mass * l + p.rod_mass * l / 2.0 - p.magnet_mass * p.magnet_pivot_offset;
    let inertia = p.fin_mass * l * l
        + p.fin_inertia
        + p.rod_mass * l * l / 3.0
        + p.magnet_mass * p.magnet_pivot_offset.powi(2);
    let k = inertia * (2.0 * PI * p.natural_frequency_hz).powi(2);
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    // Top sensor: x_S = x_B = north for a level vehicle facing north.
    let x_s_w = arr.sensors()[0].q_bs * Vector3::x();
    assert!((x_s_w - Vector3::x()).norm() < 1e-12);
    w.a_w = x_s_w * G;
    let th = run(&mut arr, &w, 1.0)[0].theta;
    // The base accelerates toward +x_S: the fins lag toward −x_S, θy < 0, with
    // k θ = −m s a cos θ.
    let mut expect = -ms * G / k;
    for _ in 0..20 {
        expect = -ms * G * expect.cos() / k;
    }
    assert!(expect < -5e-3 && expect > -1.5e-2, "{expect}");
    assert!(
        (th.y - expect).abs() < 1e-3 * expect.abs(),
        "{} vs {expect}",
        th.y
    );
    assert!(th.x.abs() < 1e-12);
}

#[test]
fn gravity_sags_the_horizontal_guard_rods() {
    // Hovering (a = 0, gravity down): the guard rods are horizontal with x_S = up, so
    // gravity pulls the fins toward −x_S: θy = −m s g / k. The top rod is vertical.
    let cfg = config();
    let p = clean();
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    w.gravity_w = Vector3::new(0.0, 0.0, G);
    let out = arr.settle(&w.inputs()).unwrap().to_vec();
    let s = &arr.sensors()[1];
    let expect = -s.mech.mass_moment * G / s.mech.stiffness;
    for o in &out[1..] {
        assert!(
            (o.theta.y - expect).abs() < 1e-3 * expect.abs(),
            "{:?}",
            o.theta
        );
    }
    assert!(out[0].theta.norm() < 1e-12);
}

#[test]
fn prop_wash_in_hover_reaches_the_guards_not_the_top() {
    let cfg = config();
    let p = WhiskerTruthParams {
        prop_wash_gain: WhiskerTruthParams::default().prop_wash_gain,
        ..clean()
    };
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    let hover = cfg.vehicle.mass * G / cfg.rotors.len() as f64;
    w.thrust = vec![hover; cfg.rotors.len()];
    let out = arr.settle(&w.inputs()).unwrap().to_vec();
    let wash_b: Vec<Vector3<f64>> = out
        .iter()
        .zip(arr.sensors())
        .map(|(o, s)| s.q_bs * (o.v_air_s - o.v_air_no_wash_s))
        .collect();
    for wb in &wash_b {
        // Along the rotor axis, downwards (+z_B).
        assert!(
            wb.x.abs() < 1e-12 && wb.y.abs() < 1e-12 && wb.z >= 0.0,
            "{wb:?}"
        );
    }
    for (i, wb) in wash_b.iter().enumerate().skip(1) {
        assert!(wb.z > 0.15 && wb.z < 0.6, "guard sensor {i}: {} m/s", wb.z);
        // The guard rods point outwards with x_S up: the wash pushes the fins down.
        assert!(out[i].theta.y < 0.0);
    }
    assert!(
        wash_b[0].z < 0.1 && wash_b[0].z < 0.25 * wash_b[1].z,
        "top: {}",
        wash_b[0].z
    );
    // Momentum theory: the wash grows with √T.
    w.thrust = vec![2.0 * hover; cfg.rotors.len()];
    let out2 = arr.settle(&w.inputs()).unwrap().to_vec();
    let ratio = (out2[1].v_air_s - out2[1].v_air_no_wash_s).norm() / wash_b[1].z;
    assert!((ratio - 2f64.sqrt()).abs() < 1e-9, "{ratio}");
    // No thrust, no wash.
    w.thrust = vec![0.0; cfg.rotors.len()];
    for o in arr.settle(&w.inputs()).unwrap() {
        assert_eq!(o.v_air_s, o.v_air_no_wash_s);
        assert_eq!(o.theta, Vector2::zeros());
    }
}

#[test]
fn airflow_includes_the_vehicle_rotation_at_the_fins() {
    // eq:rel_airflow_whisker_in_whisker_frame at the fins: −(v + ω × r_fins).
    let cfg = config();
    let mut arr = WhiskerArray::new(&cfg, &clean(), 1).unwrap();
    let mut w = World::still(arr.len());
    w.v_w = Vector3::new(3.0, 0.0, 0.0);
    w.omega_b = Vector3::new(0.0, 0.0, 2.0); // yaw right
    w.q_wb = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5);
    let out = arr.step(1e-3, &w.inputs()).unwrap().to_vec();
    for (o, s) in out.iter().zip(arr.sensors()) {
        let v_fins_b = w.q_wb.inverse() * w.v_w + w.omega_b.cross(&s.r_fins_b);
        let expect_s = s.q_bs.inverse() * (-v_fins_b);
        assert!((o.v_air_s - expect_s).norm() < 1e-12);
        // The fins are rod_length out from the pivot along the rod.
        let rod_b = s.q_bs * Vector3::z();
        assert!((s.r_fins_b - s.r_pivot_b - rod_b * 0.08).norm() < 1e-12);
    }
    // The positions to sample the wind at are the fins in NED.
    let p_w = Vector3::new(1.0, 2.0, -3.0);
    let pos = arr.sensor_positions_w(&p_w, &w.q_wb);
    for (x, s) in pos.iter().zip(arr.sensors()) {
        assert!((x - (p_w + w.q_wb * s.r_fins_b)).norm() < 1e-12);
    }
}

#[test]
fn earth_field_rotates_with_the_attitude() {
    let cfg = config();
    let p = WhiskerTruthParams {
        earth_field_ned_ut: WhiskerTruthParams::default().earth_field_ned_ut,
        ..clean()
    };
    let b_e = Vector3::from(p.earth_field_ned_ut);
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    let level = arr.settle(&w.inputs()).unwrap().to_vec();
    let r_cs = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), PI).inverse();
    for q in [
        UnitQuaternion::from_euler_angles(0.0, 0.0, PI / 2.0),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 2.0),
    ] {
        w.q_wb = q;
        let out = arr.settle(&w.inputs()).unwrap().to_vec();
        for (i, s) in arr.sensors().iter().enumerate() {
            let earth_c = |q: UnitQuaternion<f64>| r_cs * ((q * s.q_bs).inverse() * b_e);
            let expect = earth_c(q) - earth_c(UnitQuaternion::identity());
            let got = out[i].b_chip_clean_ut - level[i].b_chip_clean_ut;
            assert!(expect.norm() > 20.0, "test must be sensitive: {expect:?}");
            assert!((got - expect).norm() < 1e-6, "{i}: {got:?} vs {expect:?}");
        }
    }
}

#[test]
fn noise_and_corruption_have_the_configured_statistics() {
    let cfg = config();
    let p = WhiskerTruthParams {
        noise_ut: 3.0,
        corruption_probability: 0.01,
        corruption_magnitude_ut: 1500.0,
        ..clean()
    };
    let mut arr = WhiskerArray::new(&cfg, &p, 42).unwrap();
    let w = World::still(arr.len());
    let steps = 20_000;
    let (mut n_bad, mut n, mut sum2, mut n_axes) = (0usize, 0usize, 0.0, 0usize);
    for _ in 0..steps {
        for o in arr.step(1e-3, &w.inputs()).unwrap() {
            n += 1;
            let dev = o.b_chip_ut - o.b_chip_clean_ut;
            if o.corrupted {
                n_bad += 1;
                assert!((dev.norm() - 1500.0).abs() < 30.0, "{}", dev.norm());
            } else {
                assert!(dev.norm() < 30.0);
                sum2 += dev.norm_squared();
                n_axes += 3;
            }
        }
    }
    let expected = 0.01 * n as f64;
    let sigma = (n as f64 * 0.01 * 0.99).sqrt();
    assert!(
        (n_bad as f64 - expected).abs() < 4.0 * sigma,
        "{n_bad} corrupted of {n}, expected {expected} ± {sigma}"
    );
    let rms = (sum2 / n_axes as f64).sqrt();
    assert!((rms - 3.0).abs() < 0.05, "noise rms {rms} µT");
}

#[test]
fn mounting_offsets_are_drawn_per_sensor_and_shift_the_rest_reading() {
    let cfg = config();
    let p = WhiskerTruthParams {
        rest_offset_sigma_rad: 0.01,
        chip_misalignment_sigma_rad: 0.01,
        sensors: vec![SensorTruthOverride {
            id: 2,
            rest_offset_rad: Some([0.02, -0.01]),
            ..Default::default()
        }],
        ..clean()
    };
    let mut arr = WhiskerArray::new(&cfg, &p, 7).unwrap();
    let w = World::still(arr.len());
    let out = arr.settle(&w.inputs()).unwrap().to_vec();
    let rests: Vec<Vector2<f64>> = arr.sensors().iter().map(|s| s.mech.rest).collect();
    assert_eq!(rests[2], Vector2::new(0.02, -0.01));
    for (i, r) in rests.iter().enumerate() {
        assert!(r.norm() > 1e-5 && r.norm() < 0.06, "{i}: {r:?}");
        assert!((out[i].theta - r).norm() < 1e-12);
        let mis = arr.sensors()[i].chip_misalignment_rad;
        assert!(mis.norm() > 1e-5 && mis.norm() < 0.06);
        // The read-out sees rest offset plus chip tilt, to first order.
        let th = physics::theta_from_field(&out[i].b_chip_clean_ut, arr.sensors()[i].polarity);
        let expect = r + Vector2::new(mis.x, mis.y) * -1.0;
        assert!((th - expect).norm() < 2e-3, "{i}: {th:?} vs {expect:?}");
    }
    // The override does not reshuffle the other sensors' draws.
    let q = WhiskerTruthParams {
        sensors: vec![],
        ..p.clone()
    };
    let other = WhiskerArray::new(&cfg, &q, 7).unwrap();
    for i in [0, 1, 3] {
        assert_eq!(other.sensors()[i].mech.rest, rests[i]);
    }
    assert_ne!(other.sensors()[2].mech.rest, rests[2]);
}

#[test]
fn true_coefficient_override_changes_the_deflection() {
    let cfg = config();
    let p = WhiskerTruthParams {
        fin_anisotropy: 0.0,
        sensors: vec![SensorTruthOverride {
            id: 0,
            coeff: Some(0.025),
            ..Default::default()
        }],
        ..clean()
    };
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    assert_eq!(arr.sensors()[0].coeff, 0.025);
    assert_eq!(arr.sensors()[0].coeff_nominal, 0.020);
    let mut w = World::still(arr.len());
    w.wind[0] = wind_for(&arr, 0, Vector3::x());
    let th = arr.settle(&w.inputs()).unwrap()[0].theta;
    assert!((th.y - 0.025).abs() < 0.025 * 0.001, "{th:?}");
}

#[test]
fn deterministic_by_seed() {
    let cfg = config();
    let p = WhiskerTruthParams {
        corruption_probability: 0.05,
        ..Default::default()
    };
    let go = |seed: u64| {
        let mut arr = WhiskerArray::new(&cfg, &p, seed).unwrap();
        let mut w = World::still(arr.len());
        w.gravity_w = Vector3::new(0.0, 0.0, G);
        w.thrust = vec![2.2; 6];
        let mut all = Vec::new();
        for k in 0..300 {
            let t = k as f64 * 1e-3;
            w.v_w = Vector3::new(2.0 * t.sin(), 1.0, 0.0);
            w.omega_b = Vector3::new(0.3, -0.2, (5.0 * t).cos());
            all.extend_from_slice(arr.step(1e-3, &w.inputs()).unwrap());
        }
        all
    };
    let a = go(11);
    let b = go(11);
    let c = go(12);
    assert_eq!(a.len(), 1200);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.b_chip_ut.map(f64::to_bits), y.b_chip_ut.map(f64::to_bits));
        assert_eq!(x.theta.map(f64::to_bits), y.theta.map(f64::to_bits));
        assert_eq!(x.corrupted, y.corrupted);
    }
    assert!(a.iter().zip(&c).any(|(x, y)| x.b_chip_ut != y.b_chip_ut));
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let cfg = config();
    let mut arr = WhiskerArray::new(&cfg, &WhiskerTruthParams::default(), 1).unwrap();
    let mut w = World::still(arr.len());
    w.thrust = vec![1.0; 5];
    assert_eq!(
        arr.step(1e-3, &w.inputs()).unwrap_err(),
        WhiskerError::InputLength {
            what: "rotor_thrust",
            expected: 6,
            got: 5
        }
    );
    w.thrust = vec![1.0; 6];
    w.wind.pop();
    assert!(matches!(
        arr.step(1e-3, &w.inputs()),
        Err(WhiskerError::InputLength {
            what: "wind_at_sensor_w",
            ..
        })
    ));
    w.wind.push(Vector3::new(f64::NAN, 0.0, 0.0));
    assert_eq!(
        arr.step(1e-3, &w.inputs()).unwrap_err(),
        WhiskerError::BadInput("wind_at_sensor_w")
    );
    w.wind[3] = Vector3::zeros();
    for dt in [0.0, -1e-3, f64::NAN, 2.0] {
        assert_eq!(
            arr.step(dt, &w.inputs()).unwrap_err(),
            WhiskerError::BadInput("dt")
        );
    }
    w.omega_b.y = f64::INFINITY;
    assert_eq!(
        arr.step(1e-3, &w.inputs()).unwrap_err(),
        WhiskerError::BadInput("omega_b")
    );
    assert!(arr.last().is_empty(), "nothing advanced");
}

#[test]
fn truth_parameters_parse_with_unknown_keys_rejected() {
    let p = WhiskerTruthParams::from_toml_str(
        "noise_ut = 1.5\nfin_anisotropy = -0.03\n[[sensors]]\nid = 1\ncoeff = 0.018\n",
    )
    .unwrap();
    assert_eq!(p.noise_ut, 1.5);
    assert_eq!(p.fin_anisotropy, -0.03);
    assert_eq!(p.sensors[0].coeff, Some(0.018));
    assert_eq!(p.rod_length, WhiskerTruthParams::default().rod_length);
    let e = WhiskerTruthParams::from_toml_str("noise_uT = 1.5").unwrap_err();
    assert!(e.to_string().contains("noise_uT"), "{e}");
    let e = WhiskerTruthParams::from_toml_str("[[sensors]]\nid = 1\ncoef = 0.1").unwrap_err();
    assert!(e.to_string().contains("coef"), "{e}");
    let e = WhiskerTruthParams::from_toml_str("damping_ratio = -0.1").unwrap_err();
    assert!(
        matches!(e, WhiskerError::Param { ref key, .. } if key == "damping_ratio"),
        "{e}"
    );
    let e = WhiskerTruthParams::from_toml_str("corruption_probability = 1.5").unwrap_err();
    assert!(matches!(e, WhiskerError::Param { ref key, .. } if key == "corruption_probability"));
    // An override for a sensor the vehicle does not have.
    let p = WhiskerTruthParams::from_toml_str("[[sensors]]\nid = 9\ncoeff = 0.02").unwrap();
    assert!(matches!(
        WhiskerArray::new(&config(), &p, 1),
        Err(WhiskerError::Param { .. })
    ));
}

/// The rod's inertia, first mass moment and spring stiffness from the parameters,
/// computed here independently of the code: (I, m s, k).
fn rod_numbers(p: &WhiskerTruthParams) -> (f64, f64, f64) {
    let l = p.rod_length;
    let e = p.magnet_pivot_offset;
    let inertia =
        p.fin_mass * l * l + p.fin_inertia + p.rod_mass * l * l / 3.0 + p.magnet_mass * e * e;
    let ms = p.fin_mass * l + p.rod_mass * l / 2.0 - p.magnet_mass * e;
    let k = inertia * (2.0 * PI * p.natural_frequency_hz).powi(2);
    (inertia, ms, k)
}

#[test]
fn angular_acceleration_loads_the_rod() {
    // Top sensor: pivot r = (0, 0, −0.12) m in FRD, x_S = x_B, y_S = −y_B, z_S = −z_B.
    // Pitch acceleration α_b = (0, A, 0): α_S = (0, −A, 0), and the pivot accelerates by
    // α × r = (−0.12 A, 0, 0). Static balance about y_S:
    //   k θy = −I α_S,y + m s (z × (−a_pivot))_y = A (I + 0.12 m s).
    let cfg = config();
    let p = clean();
    let (inertia, ms, k) = rod_numbers(&p);
    let a = 50.0;
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    w.omega_dot_b = Vector3::new(0.0, a, 0.0);
    let th = arr.settle(&w.inputs()).unwrap()[0].theta;
    let expect = a * (inertia + 0.12 * ms) / k;
    assert!(expect > 5e-3, "{expect}");
    assert!(
        (th.y - expect).abs() < 2e-3 * expect,
        "{} vs {expect}",
        th.y
    );
    assert!(th.x.abs() < 1e-12);
    // The dynamics reach the same angle.
    let dyn_th = run(&mut WhiskerArray::new(&cfg, &p, 1).unwrap(), &w, 1.0)[0].theta;
    assert!((dyn_th - th).norm() < 1e-8);
}

#[test]
fn strong_airflow_tilts_the_rod_by_the_exact_geometry_and_the_stop_holds_it() {
    let cfg = config();
    let p = WhiskerTruthParams {
        fin_anisotropy: 0.0,
        ..clean()
    };
    let c = cfg.whiskers[0].coeff;
    // Below the stop: k θ = l K v² cos θ, i.e. θ = c v² cos θ, far from the small-angle
    // c v² (6 m/s: c v² = 0.72 rad, the tilted rod settles at ≈ 0.56 rad).
    let v = 6.0;
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    w.wind[0] = wind_for(&arr, 0, Vector3::x() * v);
    let th = run(&mut arr, &w, 1.0)[0].theta.y;
    let mut exact = c * v * v;
    for _ in 0..200 {
        exact = 0.5 * exact + 0.5 * c * v * v * exact.cos();
    }
    assert!(exact < p.max_tilt_rad && exact < 0.9 * c * v * v);
    assert!((th - exact).abs() < 1e-6, "{th} vs {exact}");
    // The read-out (eq:from_b_to_theta on the dipole field) stays finite and close.
    let b = arr.last()[0].b_chip_clean_ut;
    let read = physics::theta_from_field(&b, 1.0);
    assert!((read.y - th).abs() < 0.08 * th, "{read:?} vs {th}");
    // Far beyond: 25 m/s would tilt it ≈ 1.5 rad; the enclosure stops it near 0.8 rad,
    // the integration stays stable (aerodynamic sub-stepping) and finite.
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    w.wind[0] = wind_for(&arr, 0, Vector3::x() * 25.0);
    let out = run(&mut arr, &w, 0.5);
    let t = out[0].theta.norm();
    assert!(t > p.max_tilt_rad && t < p.max_tilt_rad + 0.1, "{t}");
    assert!(out[0].b_chip_ut.iter().all(|x| x.is_finite()));
    let settled = arr.settle(&w.inputs()).unwrap()[0].theta.norm();
    assert!(
        (settled - t).abs() < 1e-4,
        "settle {settled} vs dynamics {t}"
    );
}

#[test]
fn prop_wash_couples_into_the_deflection_through_the_quadratic_law() {
    // Front guard sensor: rod along x_B, x_S = −z_B (up), y_S = y_B. A 4 m/s side flow
    // along y_S with hover thrust: the wash w along +z_B = −x_S is small by itself
    // (c w² ≈ 1.5 mrad) but through |v| v it tilts the rod by c |v| w ≈ 19 mrad about
    // y_S, which a wash-free model reads as vertical wind (issue 7).
    let cfg = config();
    let p = WhiskerTruthParams {
        prop_wash_gain: WhiskerTruthParams::default().prop_wash_gain,
        fin_anisotropy: 0.0,
        ..clean()
    };
    let c = cfg.whiskers[1].coeff;
    let mut arr = WhiskerArray::new(&cfg, &p, 1).unwrap();
    let mut w = World::still(arr.len());
    w.thrust = vec![cfg.vehicle.mass * G / 6.0; 6];
    w.wind[1] = wind_for(&arr, 1, Vector3::y() * 4.0);
    let o = arr.settle(&w.inputs()).unwrap()[1];
    let wash_s = o.v_air_s - o.v_air_no_wash_s;
    assert!(wash_s.x < -0.15 && wash_s.y.abs() < 1e-12 && wash_s.z.abs() < 1e-12);
    let u = o.v_air_s;
    // The small-angle law times the tilted rod's cos |θ| (3 % at 0.25 rad).
    let expect = Vector2::new(-u.y, u.x) * (c * u.norm() * o.theta.norm().cos());
    assert!(expect.y < -0.01, "{expect:?}");
    assert!(
        (o.theta - expect).norm() < 0.005 * expect.norm(),
        "{:?} vs {expect:?}",
        o.theta
    );
}

#[test]
fn with_every_nuisance_on_the_read_out_still_follows_the_law_after_zeroing() {
    // Default truth (noise, Earth field, mounting offsets, anisotropy, wash) on a
    // hovering vehicle: zero the read-out at rest as the daemon does, then a 3 m/s
    // airflow along x_S of the top sensor reads c v² within 5 % (noise averaged).
    let cfg = config();
    let p = WhiskerTruthParams {
        corruption_probability: 0.0,
        ..Default::default()
    };
    let mut arr = WhiskerArray::new(&cfg, &p, 5).unwrap();
    let mut w = World::still(arr.len());
    w.gravity_w = Vector3::new(0.0, 0.0, G);
    w.thrust = vec![cfg.vehicle.mass * G / 6.0; 6];
    let mean_read = |arr: &mut WhiskerArray, w: &World| {
        arr.settle(&w.inputs()).unwrap();
        let mut acc = Vector2::zeros();
        for _ in 0..400 {
            let o = arr.step(1e-3, &w.inputs()).unwrap()[0];
            acc += physics::theta_from_field(&o.b_chip_ut, arr.sensors()[0].polarity);
        }
        acc / 400.0
    };
    let zero = mean_read(&mut arr, &w);
    // The raw rest reading is off by the mounting offsets and the Earth field.
    assert!(zero.norm() > 1e-3, "{zero:?}");
    let v = 3.0;
    let wind_s = Vector3::x() * v;
    w.wind[0] = wind_for(&arr, 0, wind_s);
    let read = mean_read(&mut arr, &w) - zero;
    let c = cfg.whiskers[0].coeff;
    let expect = Vector2::new(0.0, c * v * v);
    assert!(
        (read - expect).norm() < 0.05 * expect.norm(),
        "{read:?} vs {expect:?}"
    );
}
