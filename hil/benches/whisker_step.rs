//! Speed of the whisker truth physics: one 1 ms step of the paper's four sensors in
//! forward flight with hover thrust (RK4, sub-stepped), and the same with a strong wind
//! (more aerodynamic sub-steps).

use criterion::{criterion_group, criterion_main, Criterion};
use hil::truth::TruthVehicle;
use hil::whisker::{WhiskerArray, WhiskerInputs, WhiskerTruthParams};
use nalgebra::{UnitQuaternion, Vector3};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let cfg = TruthVehicle::hexa_guarded().unwrap();
    for (name, wind) in [
        ("step_1ms_4_sensors", 1.0),
        ("step_1ms_4_sensors_15mps_wind", 15.0),
    ] {
        let mut arr = WhiskerArray::new(&cfg, &WhiskerTruthParams::default(), 1).unwrap();
        let thrust = vec![cfg.vehicle.mass * 9.80665 / 6.0; 6];
        let winds = vec![Vector3::new(wind, -0.5, 0.2); arr.len()];
        let inputs = WhiskerInputs {
            q_wb: UnitQuaternion::from_euler_angles(0.05, -0.15, 0.3),
            v_w: Vector3::new(3.0, 1.0, -0.2),
            omega_b: Vector3::new(0.2, -0.3, 0.5),
            omega_dot_b: Vector3::new(1.0, 0.5, -0.2),
            a_w: Vector3::new(0.5, 0.1, 0.0),
            gravity_w: Vector3::new(0.0, 0.0, 9.80665),
            rotor_thrust: &thrust,
            wind_at_sensor_w: &winds,
        };
        c.bench_function(name, |b| {
            b.iter(|| {
                let out = arr.step(black_box(1e-3), black_box(&inputs)).unwrap();
                black_box(out[0].b_chip_ut);
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
