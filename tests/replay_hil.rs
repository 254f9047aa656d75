//! `whiskerd replay` of a fast-mode recording of the simulated world (`hil fly --record`):
//! the recording the daemon would have made must give the estimates the live daemon gives.
//! Wind-phase accuracy of the four-phase experiment's first 35 s (hover, blowers on), from
//! the replay's own truth alignment (WHISKER_SIM_TRUTH).

use hil::recording::record_scenario;
use std::path::PathBuf;
use whiskerd::replay::{rmse, run_records};

#[test]
fn replay_of_a_fast_mode_recording_tracks_the_truth() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (loaded, records) =
        record_scenario(root.join("hil/scenarios/four_phase.toml"), None, Some(35.0)).unwrap();
    let run = run_records(&loaded.config, &[], &records).unwrap();
    let reports = run.reports();
    assert!(reports.len() > 340, "{} estimates", reports.len());
    let t_of = |sim_s: f64| {
        let k = run
            .truth
            .partition_point(|t| (t.sim_time_us as f64) < sim_s * 1e6);
        run.truth[k.min(run.truth.len() - 1)].t_us
    };
    let bad: Vec<String> = reports
        .iter()
        .filter(|r| r.t_us > t_of(6.0) && r.t_us < t_of(19.0))
        .filter(|r| !r.is_ok() || r.health & whiskerd::pipeline::health::NOT_SEPARABLE != 0)
        .map(|r| {
            format!(
                "{} {}",
                r.t_us,
                whiskerd::pipeline::health::describe(r.health)
            )
        })
        .collect();
    // In the hover every estimate is separable (the whiskers are fused).
    assert!(bad.is_empty(), "whiskers not fused in the hover: {bad:?}");
    // Hover (no wind): RMSE per axis.
    let (hover, n) = rmse(&run, t_of(8.0), t_of(19.0)).unwrap();
    assert!(n >= 100);
    // Blowers on (3.6 m/s from the south).
    let (wind, m) = rmse(&run, t_of(25.0), t_of(35.0)).unwrap();
    assert!(m >= 90);
    eprintln!("hover {hover:?}\nwind {wind:?}");
    // [quantity][axis]: 0 v_air_b, 1 v_wind_w, 2 f_drag_w, 3 f_touch_w. Horizontal axes
    // tight in the hover, looser with the blowers (the jet is narrower than the frame: the
    // whiskers see less than the centreline wind at the CoM). Vertical: the issue-7
    // options (thrust-scale state, wash model) and the on-ground whisker zero; measured
    // 0.17 / 0.21 m/s of vertical wind and < 0.001 N of vertical touch (13:50 UTC).
    for k in 0..2 {
        assert!(hover[1][k] < 0.2 && wind[1][k] < 1.0, "wind axis {k}");
        assert!(hover[3][k] < 0.3 && wind[3][k] < 0.9, "touch axis {k}");
    }
    assert!(hover[1][2] < 0.35 && wind[1][2] < 0.45, "vertical wind");
    assert!(hover[3][2] < 0.1 && wind[3][2] < 0.1, "vertical touch");

    // The estimate CSV carries the truth interpolated to each estimate: the touch error
    // recomputed from it over the blower window is the replay's own RMSE.
    let csv = std::env::temp_dir().join(format!("whiskerd-replay-hil-{}.csv", std::process::id()));
    whiskerd::replay::write_csv(&run, &csv).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let _ = std::fs::remove_file(&csv);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (c_t, c_h) = (col("time_us"), col("health"));
    let (c_est, c_truth) = (col("f_touch_w_n"), col("truth_f_touch_w_n"));
    // time, health, source; 5 estimated 3-vectors with variances; thrust scale and wind
    // fall-off with σ; 4 truth 3-vectors.
    assert_eq!(header.len(), 3 + 5 * 6 + 2 * 2 + 4 * 3);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), reports.len());
    let (mut sum, mut k) = (0.0, 0usize);
    for r in &rows {
        let t: u64 = r[c_t].parse().unwrap();
        let h: u32 = r[c_h].parse().unwrap();
        if t < t_of(25.0) || t >= t_of(35.0) || h & whiskerd::pipeline::health::FILTER_OK == 0 {
            continue;
        }
        let e: f64 = r[c_est].parse::<f64>().unwrap() - r[c_truth].parse::<f64>().unwrap();
        sum += e * e;
        k += 1;
    }
    assert_eq!(k, m);
    let from_csv = (sum / k as f64).sqrt();
    assert!(
        (from_csv - wind[3][0]).abs() < 1e-9,
        "{from_csv} vs {}",
        wind[3][0]
    );
}
