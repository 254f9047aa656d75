//! Bad input never panics: NaN and out-of-order inputs are rejected with typed errors and
//! counted; gated samples leave the state alone; a numerical failure is reported and
//! `reset` recovers.

use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};
use whiskerd::config::Config;
use whiskerd::estimator::{
    AirflowMeasurement, ControlInput, EstimatorError, FilterStatus, Odometry, UpdateOutcome,
    WhiskerAngles, WindForceFilter, MAX_PREDICT_US,
};

fn config() -> Config {
    Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap()
}

fn hover_odom() -> Odometry {
    Odometry {
        p_w: Vector3::new(0.0, 0.0, -2.0),
        q_wb: UnitQuaternion::identity(),
        v_w: Vector3::zeros(),
        omega_b: Vector3::zeros(),
    }
}

fn hover_u(cfg: &Config) -> ControlInput {
    ControlInput {
        f_cmd: cfg.vehicle.mass * cfg.vehicle.gravity,
        tau_cmd_b: Vector3::zeros(),
    }
}

fn running() -> (Config, WindForceFilter) {
    let cfg = config();
    let mut f = WindForceFilter::new(&cfg).unwrap();
    assert_eq!(f.status(), FilterStatus::Uninitialized);
    assert_eq!(
        f.update_odometry(1_000_000, &hover_odom()).unwrap(),
        UpdateOutcome::Initialized
    );
    assert_eq!(f.status(), FilterStatus::Running);
    (cfg, f)
}

#[test]
fn calls_before_initialization_are_typed_errors() {
    let cfg = config();
    let mut f = WindForceFilter::new(&cfg).unwrap();
    assert_eq!(
        f.predict_to(10, &hover_u(&cfg)),
        Err(EstimatorError::NotInitialized)
    );
    assert_eq!(
        f.update_whiskers(10, &WhiskerAngles::default()),
        Err(EstimatorError::NotInitialized)
    );
    let e = f.estimate();
    assert_eq!(e.status, FilterStatus::Uninitialized);
    assert!(e.f_ext_w.mean.x.is_nan() && !e.wind_touch_separable);
}

#[test]
fn nan_measurements_are_rejected_and_counted() {
    let (cfg, mut f) = running();
    let before = *f.state();
    let mut o = hover_odom();
    o.v_w.y = f64::NAN;
    assert_eq!(
        f.update_odometry(1_010_000, &o),
        Err(EstimatorError::InvalidInput { what: "odometry" })
    );
    let mut o = hover_odom();
    o.q_wb = UnitQuaternion::new_unchecked(Quaternion::new(0.5, 0.0, 0.0, 0.0));
    assert!(matches!(
        f.update_odometry(1_010_000, &o),
        Err(EstimatorError::InvalidInput { .. })
    ));
    assert_eq!(f.counters().odometry.rejected_invalid, 2);

    let mut w = WhiskerAngles::default();
    w.theta[1] = Some(Vector2::new(0.01, f64::NAN));
    assert_eq!(
        f.update_whiskers(1_010_000, &w),
        Err(EstimatorError::InvalidInput {
            what: "whisker angle"
        })
    );
    let mut w = WhiskerAngles::default();
    w.theta[5] = Some(Vector2::new(0.01, 0.0));
    assert_eq!(
        f.update_whiskers(1_010_000, &w),
        Err(EstimatorError::UnknownWhisker {
            slot: 5,
            configured: 4
        })
    );
    assert_eq!(f.counters().whiskers.rejected_invalid, 2);

    let a = AirflowMeasurement {
        v_air_b: Vector3::new(f64::INFINITY, 0.0, 0.0),
        sigma: None,
    };
    assert!(f.update_airflow(1_010_000, &a).is_err());
    let a = AirflowMeasurement {
        v_air_b: Vector3::zeros(),
        sigma: Some(Vector3::new(0.3, 0.0, 0.3)),
    };
    assert!(f.update_airflow(1_010_000, &a).is_err());
    assert_eq!(f.counters().airflow.rejected_invalid, 2);

    let mut u = hover_u(&cfg);
    u.tau_cmd_b.z = f64::NAN;
    assert_eq!(
        f.predict_to(1_010_000, &u),
        Err(EstimatorError::InvalidInput {
            what: "control input"
        })
    );
    assert_eq!(f.counters().predictions_rejected, 1);
    // Nothing moved, nothing diverged.
    assert_eq!(*f.state(), before);
    assert_eq!(f.time_us(), 1_000_000);
    assert_eq!(f.status(), FilterStatus::Running);
}

#[test]
fn time_going_backwards_is_rejected_and_counted() {
    let (cfg, mut f) = running();
    let u = hover_u(&cfg);
    f.predict_to(1_020_000, &u).unwrap();
    assert_eq!(
        f.predict_to(1_010_000, &u),
        Err(EstimatorError::TimeWentBackwards {
            t_us: 1_010_000,
            filter_t_us: 1_020_000
        })
    );
    assert_eq!(
        f.update_odometry(1_019_999, &hover_odom()),
        Err(EstimatorError::TimeWentBackwards {
            t_us: 1_019_999,
            filter_t_us: 1_020_000
        })
    );
    assert_eq!(f.counters().odometry.rejected_time, 1);
    assert_eq!(f.counters().predictions_rejected, 1);
    // Same time is fine (a second measurement of the same instant).
    assert!(matches!(
        f.update_odometry(1_020_000, &hover_odom()).unwrap(),
        UpdateOutcome::Fused { dim: 12, .. }
    ));
    // A gap beyond the limit is refused, not integrated for minutes.
    assert_eq!(
        f.predict_to(1_020_000 + MAX_PREDICT_US + 1, &u),
        Err(EstimatorError::GapTooLong {
            dt_us: MAX_PREDICT_US + 1,
            max_us: MAX_PREDICT_US
        })
    );
    assert_eq!(f.time_us(), 1_020_000);
}

#[test]
fn updates_predict_to_their_time_with_the_held_input() {
    let (cfg, mut f) = running();
    // Hold 20 % more than hover thrust: an update 0.1 s later finds the vehicle predicted
    // climbing at (0.2 g) · 0.1 s ≈ 0.2 m/s.
    let mut u = hover_u(&cfg);
    u.f_cmd *= 1.2;
    f.apply_control(1_000_000, &u).unwrap();
    let mut w = WhiskerAngles::default();
    w.theta[0] = Some(Vector2::zeros());
    f.update_whiskers(1_100_000, &w).unwrap();
    assert_eq!(f.time_us(), 1_100_000);
    let vz = f.state().v_w.z;
    assert!((vz + 0.2 * 9.80665 * 0.1).abs() < 0.05, "{vz}");
    assert_eq!(f.held_control(), &u);
}

#[test]
fn outlier_is_gated_and_leaves_the_state_alone() {
    let (cfg, mut f) = running();
    let u = hover_u(&cfg);
    for k in 1..=50u64 {
        f.predict_to(1_000_000 + k * 10_000, &u).unwrap();
        f.update_odometry(1_000_000 + k * 10_000, &hover_odom())
            .unwrap();
    }
    let before = *f.state();
    let p_before = *f.covariance();
    let mut o = hover_odom();
    o.p_w.x += 5.0; // a 5 m glitch, 500 σ
    match f.update_odometry(1_500_000, &o).unwrap() {
        UpdateOutcome::Gated {
            nis,
            threshold,
            dim,
        } => {
            assert_eq!(dim, 12);
            assert!(nis > threshold);
            assert!((threshold - f.gate_threshold(12)).abs() == 0.0);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(*f.state(), before);
    assert_eq!(*f.covariance(), p_before);
    assert_eq!(f.counters().odometry.rejected_gate, 1);
    // A whisker sample claiming a 10 m/s airflow on a hovering vehicle in the still air it
    // has seen so far: also gated.
    let mut w = WhiskerAngles::default();
    for i in 0..4 {
        w.theta[i] = Some(Vector2::new(0.0, 2.0));
    }
    assert!(matches!(
        f.update_whiskers(1_500_000, &w).unwrap(),
        UpdateOutcome::Gated { dim: 8, .. }
    ));
    assert_eq!(f.counters().whiskers.rejected_gate, 1);
    assert_eq!(
        f.update_whiskers(1_500_000, &WhiskerAngles::default())
            .unwrap(),
        UpdateOutcome::Skipped
    );
}

#[test]
fn gate_thresholds_are_chi_square_quantiles() {
    let (_, f) = running();
    // gate_probability 0.9999. Reference values from the closed forms of the upper tail:
    // χ²(2): −2 ln(1e-4); χ²(3): erfc(√(x/2)) + √(2x/π) e^{−x/2}; χ²(12): e^{−x/2} Σ_{j<6} (x/2)^j/j!.
    assert!((f.gate_threshold(2) - 18.420681).abs() < 1e-5);
    assert!((f.gate_threshold(3) - 21.107513).abs() < 1e-5);
    assert!((f.gate_threshold(12) - 39.134404).abs() < 1e-5);
}

#[test]
fn numerical_failure_is_reported_and_reset_recovers() {
    let (cfg, mut f) = running();
    // A finite but absurd thrust overflows the propagation.
    let u = ControlInput {
        f_cmd: 1e306,
        tau_cmd_b: Vector3::zeros(),
    };
    let err = f.predict_to(1_010_000, &u).unwrap_err();
    assert!(
        matches!(
            err,
            EstimatorError::NonFiniteState { stage: "predict" }
                | EstimatorError::NotPositiveDefinite { stage: "predict" }
        ),
        "{err:?}"
    );
    assert_eq!(f.status(), FilterStatus::Diverged);
    assert_eq!(f.counters().numerical_failures, 1);
    assert_eq!(
        f.update_odometry(1_020_000, &hover_odom()),
        Err(EstimatorError::Diverged)
    );
    assert_eq!(f.estimate().status, FilterStatus::Diverged);
    f.reset();
    assert_eq!(f.status(), FilterStatus::Uninitialized);
    assert_eq!(
        f.update_odometry(1_030_000, &hover_odom()).unwrap(),
        UpdateOutcome::Initialized
    );
    f.predict_to(1_040_000, &hover_u(&cfg)).unwrap();
    assert!(matches!(
        f.update_odometry(1_040_000, &hover_odom()).unwrap(),
        UpdateOutcome::Fused { .. }
    ));
    assert_eq!(f.counters().resets, 1);
    assert_eq!(f.estimate().status, FilterStatus::Running);
}

#[test]
fn set_covariance_refuses_non_positive_definite() {
    let (_, mut f) = running();
    let mut p = *f.covariance();
    p[(0, 0)] = -1.0;
    assert!(f.set_covariance(&p).is_err());
    let mut p = *f.covariance();
    p[(0, 1)] = 1e-3;
    assert!(f.set_covariance(&p).is_err(), "asymmetric");
    let p = *f.covariance() * 2.0;
    f.set_covariance(&p).unwrap();
    assert_eq!(*f.covariance(), p);
}

#[test]
fn persistent_odometry_jump_reinitializes_kinematics_and_keeps_wind() {
    let (cfg, mut f) = running();
    let u = hover_u(&cfg);
    let mut t = 1_000_000;
    for _ in 0..50 {
        t += 10_000;
        f.predict_to(t, &u).unwrap();
        f.update_odometry(t, &hover_odom()).unwrap();
    }
    let wind = f.state().v_wind_w;
    let idx_wind = whiskerd::estimator::state::idx::V_WIND;
    let mut p_wind = nalgebra::Matrix3::zeros();
    // The autopilot's estimate jumps by 3 m and stays there.
    let mut jumped = hover_odom();
    jumped.p_w.x += 3.0;
    let n = whiskerd::estimator::ODOMETRY_REJECTIONS_BEFORE_RESET;
    for k in 1..=n {
        t += 10_000;
        f.predict_to(t, &u).unwrap();
        p_wind = f
            .covariance()
            .fixed_view::<3, 3>(idx_wind, idx_wind)
            .into_owned();
        let out = f.update_odometry(t, &jumped).unwrap();
        if k < n {
            assert!(matches!(out, UpdateOutcome::Gated { .. }), "{k}: {out:?}");
        } else {
            assert!(
                matches!(out, UpdateOutcome::KinematicsReset { .. }),
                "{out:?}"
            );
        }
    }
    assert_eq!(f.counters().kinematic_resets, 1);
    assert_eq!(f.state().p_w, jumped.p_w);
    // Wind untouched (predictions move it only by rounding).
    assert!((f.state().v_wind_w - wind).norm() < 1e-12);
    assert_eq!(
        f.covariance()
            .fixed_view::<3, 3>(idx_wind, idx_wind)
            .into_owned(),
        p_wind
    );
    t += 10_000;
    f.predict_to(t, &u).unwrap();
    assert!(matches!(
        f.update_odometry(t, &jumped).unwrap(),
        UpdateOutcome::Fused { .. }
    ));
}
