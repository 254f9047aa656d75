//! Speed of the simulated world: one physics step (RK4 vehicle, controller, wind, IMU,
//! odometry, four whisker rods) and the bare vehicle RK4 step. Fast mode must stay well
//! above real time (1000 steps per simulated second).

use criterion::{criterion_group, criterion_main, Criterion};
use hil::scenario::Scenario;
use hil::sim::Sim;
use hil::vehicle::{StillAir, TruthConfig, VehicleParams, VehicleState, MAX_ROTORS};
use nalgebra::Vector3;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/four_phase.toml");
    let loaded = Scenario::load(dir).unwrap();
    let mut sim = Sim::new(&loaded.scenario, &loaded.truth, None).unwrap();
    // Into the windy, pulled hover (phase 3).
    sim.run_until(45.0, |_| {});
    c.bench_function("sim_step_four_phase", |b| {
        b.iter(|| black_box(sim.step()));
    });

    let cfg = hil::truth::TruthVehicle::hexa_guarded().unwrap();
    let p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
    let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -1.5), 0.0);
    s.rotor_speed[..6].fill(0.6);
    let mut u = [0.0; MAX_ROTORS];
    u[..6].fill(0.45);
    c.bench_function("vehicle_rk4_step", |b| {
        b.iter(|| black_box(p.rk4_step(0.0, 1e-3, black_box(&s), &u, &StillAir)));
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(std::time::Duration::from_secs(3)).warm_up_time(std::time::Duration::from_secs(1));
    targets = bench
}
criterion_main!(benches);
