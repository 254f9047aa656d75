//! The LSTM airflow source in the pipeline: fusion through `update_airflow` and the runtime
//! fallback to the whisker model.

use super::synthetic::{fly, reports, run_pipeline, Encoder, Flight};
use super::tests::config;
use super::*;
use crate::estimator::synthetic::Scenario;
use crate::lstm::{LstmModel, LstmWeights, Normalisation};
use nalgebra::{SMatrix, SVector, Vector3};

/// A network whose output is the constant `v` (zero weights, output mean `v`): stands in for
/// a perfectly trained model in hover, where the true v_air_b is constant.
fn constant_model(v: Vector3<f64>) -> LstmModel {
    let mut norm = Normalisation::identity();
    norm.output_mean = v.cast::<f32>();
    LstmModel {
        weights: LstmWeights {
            w_ih0: SMatrix::zeros(),
            w_hh0: SMatrix::zeros(),
            b0: SVector::zeros(),
            w_ih1: SMatrix::zeros(),
            w_hh1: SMatrix::zeros(),
            b1: SVector::zeros(),
            fc_w: SMatrix::zeros(),
            fc_b: SVector::zeros(),
        },
        norm,
        sigma_v_air_b: Vector3::repeat(0.2),
        seq_len: 5,
        metadata: Default::default(),
    }
}

fn hover_in_wind() -> (Config, Flight) {
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let sc = Scenario {
        wind_w: Vector3::new(3.0, -1.0, 0.0),
        ..Scenario::default()
    };
    let f = fly(&cfg, sc, 11, 6.0, &enc);
    (cfg, f)
}

fn with_imu(inputs: &[Input]) -> Vec<Input> {
    let mut out = Vec::with_capacity(inputs.len() * 2);
    for i in inputs {
        if matches!(i.kind, InputKind::Odometry(_)) {
            out.push(Input {
                t_us: i.t_us,
                kind: InputKind::Imu(ImuSample {
                    accel_b: Vector3::new(0.0, 0.0, -9.81),
                    gyro_b: Vector3::zeros(),
                }),
            });
        }
        out.push(*i);
    }
    out
}

fn run_lstm(cfg: &Config, inputs: &[Input], model: LstmModel) -> (Vec<Report>, Pipeline) {
    let mut p = Pipeline::new(cfg, &[]).unwrap();
    p.set_lstm(cfg, model).unwrap();
    for inp in inputs {
        p.push(inp.t_us, *inp);
    }
    p.flush();
    let out: Vec<Output> = p.drain_outputs().collect();
    (reports(&out), p)
}

#[test]
fn lstm_airflow_is_fused_and_recovers_the_wind() {
    let (cfg, f) = hover_in_wind();
    let n = f.truth.len() as f64;
    let v_air_mean = f.truth.iter().map(|t| t.v_air_b).sum::<Vector3<f64>>() / n;
    assert!(v_air_mean.norm() > 2.5, "{v_air_mean}");
    let inputs = with_imu(&f.inputs);
    let (rs, p) = run_lstm(&cfg, &inputs, constant_model(v_air_mean));
    assert_eq!(p.counters().lstm_fallbacks, 0);
    assert_eq!(p.airflow_source(), AirflowSource::Lstm);
    let t0 = f.truth[0].t_us;
    let late: Vec<&Report> = rs.iter().filter(|r| r.t_us - t0 >= 3_000_000).collect();
    assert!(late.len() > 20);
    // Wind 3.2 m/s, 3..6 s: mean error below 0.3 m/s (as the whisker-model pipeline test),
    // no single error above 0.6 m/s.
    let mut sum = 0.0;
    for r in &late {
        assert_eq!(r.airflow_source, AirflowSource::Lstm);
        let tr = f.truth.iter().rev().find(|t| t.t_us <= r.t_us).unwrap();
        let e = (r.estimate.v_wind_w.mean - tr.state.v_wind_w).norm();
        assert!(e < 0.6, "wind error {e} m/s at {}", r.t_us - t0);
        sum += e;
    }
    let mean = sum / late.len() as f64;
    assert!(mean < 0.3, "mean wind error {mean} m/s");
    // The filter's airflow updates came through update_airflow, not the whisker model.
    assert!(p.filter().counters().airflow.accepted > 100);
    // Only the seq_len − 1 = 4 cycles while the window fills used the whisker model.
    assert_eq!(p.filter().counters().whiskers.accepted, 4);
}

#[test]
fn incomplete_lstm_inputs_fall_back_to_the_whisker_model_exactly() {
    let (cfg, f) = hover_in_wind();
    // No IMU stream: the LSTM can never run.
    let (rs, p) = run_lstm(&cfg, &f.inputs, constant_model(Vector3::new(9.0, 9.0, 9.0)));
    let (out_ref, p_ref) = run_pipeline(&cfg, &f.inputs, |_| 0);
    let rs_ref = reports(&out_ref);
    assert_eq!(
        rs, rs_ref,
        "fallback must be the whisker-model pipeline bit for bit"
    );
    assert!(
        p.counters().lstm_fallbacks > 200,
        "{}",
        p.counters().lstm_fallbacks
    );
    assert_eq!(p.airflow_source(), AirflowSource::WhiskerModel);
    assert_eq!(p.filter().counters().airflow.accepted, 0);
    assert_eq!(
        p.filter().counters().whiskers.accepted,
        p_ref.filter().counters().whiskers.accepted
    );
}
