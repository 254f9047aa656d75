//! The wind–force filter on synthetic data: a hexarotor hovering in a 3 m/s wind is
//! pulled with 4 N after 8 s. Prints estimate vs truth once per second.
//!
//! The data come from `whiskerd::estimator::synthetic`, a generator built from the
//! filter's own models plus noise (a check of the filter, not a simulation of reality).
//!
//! ```sh
//! cargo run --release --example synthetic [config/hexarotor.toml] [--no-whiskers]
//! ```

use nalgebra::Vector3;
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::{Scenario, SyntheticRun, Trajectory};
use whiskerd::estimator::{EstimatorError, WindForceFilter};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map(String::as_str)
        .unwrap_or("config/hexarotor.toml");
    let no_whiskers = args.iter().any(|a| a == "--no-whiskers");
    let cfg = Config::load(path)?;
    let scenario = Scenario {
        trajectory: Trajectory::Hover(Vector3::new(0.0, 0.0, -2.0)),
        wind_w: Vector3::new(3.0, 0.0, 0.0),
        touch_w: Vector3::new(0.0, -4.0, 0.0),
        touch_start_us: 8_000_000,
        whiskers: !no_whiskers,
        ..Scenario::default()
    };
    let mut run = SyntheticRun::new(&cfg, scenario, 1);
    let mut filter = WindForceFilter::new(&cfg)?;
    let fmt = |v: &Vector3<f64>| format!("[{:6.2} {:6.2} {:6.2}]", v.x, v.y, v.z);
    println!(
        "   t  | wind est / truth [m/s]                   | drag est / truth [N]                     | touch est / truth [N]                    | sep"
    );
    for _ in 0..16_000 {
        for ev in run.events().into_iter().flatten() {
            match ev.apply_to(&mut filter) {
                // Whisker samples before the first odometry sample.
                Ok(_) | Err(EstimatorError::NotInitialized) => {}
                Err(e) => eprintln!("t = {} µs: {e}", ev.time_us()),
            }
        }
        if run.time_us().is_multiple_of(1_000_000) && run.time_us() > 0 {
            let e = filter.estimate();
            let t = run.truth();
            println!(
                "{:5.1} | {} {} | {} {} | {} {} | {}",
                run.time_us() as f64 * 1e-6,
                fmt(&e.v_wind_w.mean),
                fmt(&t.state.v_wind_w),
                fmt(&e.f_drag_w.mean),
                fmt(&t.f_drag_w),
                fmt(&e.f_touch_w.mean),
                fmt(&t.state.f_touch_w),
                e.wind_touch_separable
            );
        }
        run.advance();
    }
    let c = filter.counters();
    println!(
        "odometry fused {} gated {}; whiskers fused {} gated {}; numerical failures {}",
        c.odometry.accepted,
        c.odometry.rejected_gate,
        c.whiskers.accepted,
        c.whiskers.rejected_gate,
        c.numerical_failures
    );
    Ok(())
}
