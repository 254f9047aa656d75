//! Filter consistency on model-consistent synthetic data (every noise the filter assumes,
//! with the configured densities; uniform wind, so `filter.wind_gradient = 0`): NEES of the error state and NIS of each update type,
//! averaged over Monte-Carlo runs, fall inside two-sided 95 % chi-square bounds.
//!
//! The thrust scale is not adapted here (`filter.thrust_scale.adapt = false`): it stays
//! the known constant it is in the truth (error exactly 0), and the NEES has N_ERR − 1
//! degrees of freedom. (Its no-vertical-touch prior is not a model of this world, which
//! has a random-walk touch in every axis.)

use nalgebra::Vector3;
use whiskerd::config::Config;
use whiskerd::estimator::chi2::chi_square_quantile;
use whiskerd::estimator::state::N_ERR;
use whiskerd::estimator::synthetic::{Event, Scenario, SyntheticRun};
use whiskerd::estimator::{EstimatorError, UpdateOutcome, WindForceFilter};

const RUNS: usize = 25;
const CHECK_EVERY_US: u64 = 500_000;
const FIRST_CHECK_US: u64 = 2_000_000;
const DURATION_US: u64 = 10_000_000;

#[test]
fn nees_and_nis_are_consistent() {
    let mut cfg =
        Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap();
    // The synthetic wind is uniform: no representativeness error at the whiskers, so the
    // filter consistent with this world has none either.
    cfg.filter.wind_gradient = 0.0;
    cfg.filter.thrust_scale.adapt = false;
    let n_checks = ((DURATION_US - FIRST_CHECK_US) / CHECK_EVERY_US + 1) as usize;
    let mut nees_sum = vec![0.0; n_checks];
    // Output NEES (3-dof each): f_drag_w, f_ext_w, v_air_b, whose covariances come through
    // the unscented transform.
    let mut out_nees = [0.0f64; 3];
    let mut out_count = 0usize;
    // (sum of NIS, sum of dims, count) per source: odometry, whiskers, airflow.
    let mut nis = [(0.0f64, 0usize, 0usize); 3];
    for run in 0..RUNS {
        let sc = Scenario {
            wind_w: Vector3::new(3.0, -1.0, 0.0),
            touch_w: Vector3::new(0.0, 2.0, 0.0),
            disturbance_random_walk: true,
            kinematic_noise: true,
            measurement_noise: true,
            whiskers: true,
            airflow: true,
            ..Scenario::default()
        };
        let mut gen = SyntheticRun::new(&cfg, sc, 1000 + run as u64);
        let mut f = WindForceFilter::new(&cfg).unwrap();
        let mut k = 0;
        while gen.time_us() <= DURATION_US {
            for ev in gen.events().into_iter().flatten() {
                let src = match ev {
                    Event::Odometry(..) => 0,
                    Event::Whiskers(..) => 1,
                    Event::Airflow(..) => 2,
                    Event::Control(..) => 3,
                };
                match ev.apply_to(&mut f) {
                    Ok(Some(UpdateOutcome::Fused { nis: v, dim }))
                    | Ok(Some(UpdateOutcome::Gated { nis: v, dim, .. }))
                        if gen.time_us() >= FIRST_CHECK_US =>
                    {
                        nis[src].0 += v;
                        nis[src].1 += dim;
                        nis[src].2 += 1;
                    }
                    Ok(_) | Err(EstimatorError::NotInitialized) => {}
                    Err(e) => panic!("{e}"),
                }
            }
            let t = gen.time_us();
            if t >= FIRST_CHECK_US && (t - FIRST_CHECK_US).is_multiple_of(CHECK_EVERY_US) {
                assert!(!f.thrust_scale_adapting());
                let e = gen.truth().state.boxminus(f.state());
                let p = f.covariance();
                let v = p.cholesky().unwrap().solve(&e).dot(&e);
                nees_sum[k] += v;
                k += 1;
                let est = f.estimate();
                let tr = gen.truth();
                for (acc, (e, truth)) in out_nees.iter_mut().zip([
                    (est.f_drag_w, tr.f_drag_w),
                    (est.f_ext_w, tr.f_drag_w + tr.state.f_touch_w),
                    (est.v_air_b, tr.v_air_b),
                ]) {
                    let d = e.mean - truth;
                    *acc += e.cov.cholesky().unwrap().solve(&d).dot(&d);
                }
                out_count += 1;
            }
            gen.advance();
        }
    }
    let n = RUNS as u32 * (N_ERR as u32 - 1);
    let lo = chi_square_quantile(0.025, n).unwrap() / RUNS as f64;
    let hi = chi_square_quantile(0.975, n).unwrap() / RUNS as f64;
    let avg: Vec<f64> = nees_sum.iter().map(|s| s / RUNS as f64).collect();
    println!("NEES 95% bounds [{lo:.2}, {hi:.2}] per check: {avg:.2?}");
    // Each check's run-average NEES is inside the two-sided 95 % bounds of χ²(RUNS·18)/RUNS
    // (allowing 10 % of the checks out, as 95 % bounds do by design); so is their mean.
    let inside = avg.iter().filter(|&&v| v >= lo && v <= hi).count();
    assert!(
        inside * 10 >= avg.len() * 9,
        "{inside} of {} inside",
        avg.len()
    );
    let mean = avg.iter().sum::<f64>() / avg.len() as f64;
    assert!(mean >= lo && mean <= hi, "mean NEES {mean}");
    // Outputs: the run-averaged 3-dof NEES, averaged over the checks, is inside the
    // two-sided 95 % bounds of χ²(3 · RUNS)/RUNS (as for the state NEES above; the checks
    // are not independent in time, so no tighter pooled bound is claimed).
    let n3 = 3 * RUNS as u32;
    let (olo, ohi) = (
        chi_square_quantile(0.025, n3).unwrap() / RUNS as f64,
        chi_square_quantile(0.975, n3).unwrap() / RUNS as f64,
    );
    for (name, v) in ["f_drag_w", "f_ext_w", "v_air_b"].iter().zip(out_nees) {
        let mean = v / out_count as f64;
        println!("output NEES {name}: mean {mean:.2} (3 dof), 95% [{olo:.2}, {ohi:.2}]");
        assert!(
            mean >= olo && mean <= ohi,
            "{name}: {mean} outside [{olo}, {ohi}]"
        );
    }
    for (name, (s, dims, count)) in ["odometry", "whiskers", "airflow"].iter().zip(nis) {
        // Σ NIS over all runs and updates ~ χ²(Σ dim) for a consistent filter (innovations
        // are white). Two-sided 99.9 % bounds; they are tight (±1–3 %) at these sizes.
        let dof = dims as u32;
        let lo = chi_square_quantile(0.0005, dof).unwrap();
        let hi = chi_square_quantile(0.9995, dof).unwrap();
        println!("NIS {name}: {s:.1} over {count} updates, dof {dof}, 99.9% [{lo:.1}, {hi:.1}]");
        assert!(count > 1000, "{name}: only {count} updates");
        assert!(
            s >= lo && s <= hi,
            "{name}: NIS sum {s} outside [{lo}, {hi}]"
        );
    }
}
