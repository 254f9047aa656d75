//! `whiskerd plot`: time-series figures of one flight, from a recording (`.tlog`) or from a
//! replay's estimate CSV ([`crate::replay::write_csv`]).
//!
//! A recording is replayed through the pipeline ([`crate::replay::run_records`], the same
//! code as `whiskerd replay`), which gives every estimate with its covariance and the
//! states the published messages leave out (thrust scale); for a recording of the live
//! daemon, made with the same configuration, that replay reproduces the published
//! estimates exactly, and the summary says whether it did. Figures (estimates with
//! FILTER_OK; the truth overlaid where the recording has WHISKER_SIM_TRUTH):
//!
//! - `wind.png`: wind NED with ±1 σ;
//! - `airflow.png`: relative airflow, body FRD, with ±1 σ;
//! - `forces.png`: drag and interaction (touch) force NED with ±1 σ;
//! - `thrust_scale.png`: the thrust-scale state with ±1 σ;
//! - `health.png`: every AIRFLOW_HEALTH bit over time (all estimates);
//! - `rates.png`: the inputs' rates per message type, 1 s bins (recordings only).

use super::{colors, Figure, Panel, PlotError, Series};
use crate::config::Config;
use crate::dialect::MavMessage;
use crate::pipeline::{health, Report};
use crate::record::Record;
use crate::replay::{ReplayError, ReplayRun, TruthSample};
use nalgebra::Vector3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Errors of `whiskerd plot`.
#[derive(Debug, thiserror::Error)]
pub enum PlotCommandError {
    /// Reading or replaying the recording.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// Drawing.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A CSV that is not a replay's estimate CSV.
    #[error("{path}:{line}: {message}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// Line (1-based; 1 is the header).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Reading the CSV or creating the output directory.
    #[error("{path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Nothing to plot.
    #[error("{0}: no estimates")]
    Empty(PathBuf),
}

/// Mean and standard deviation of a 3-vector over time, per axis.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Vec3Series {
    /// Means per axis.
    pub mean: [Vec<f64>; 3],
    /// 1-σ per axis.
    pub sd: [Vec<f64>; 3],
}

impl Vec3Series {
    fn push(&mut self, mean: &Vector3<f64>, var: &Vector3<f64>) {
        for k in 0..3 {
            self.mean[k].push(mean[k]);
            self.sd[k].push(var[k].max(0.0).sqrt());
        }
    }
}

/// The simulator's truth over time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TruthSeries {
    /// Time since the start of the recording [s].
    pub t_s: Vec<f64>,
    /// Wind NED [m/s].
    pub wind: [Vec<f64>; 3],
    /// Relative airflow FRD [m/s].
    pub v_air: [Vec<f64>; 3],
    /// Drag NED [N].
    pub drag: [Vec<f64>; 3],
    /// Interaction force NED [N].
    pub touch: [Vec<f64>; 3],
}

impl TruthSeries {
    fn push(&mut self, t_s: f64, v: [&Vector3<f64>; 4]) {
        self.t_s.push(t_s);
        for (q, x) in [
            &mut self.wind,
            &mut self.v_air,
            &mut self.drag,
            &mut self.touch,
        ]
        .into_iter()
        .zip(v)
        {
            for (axis, value) in q.iter_mut().zip(x.iter()) {
                axis.push(*value);
            }
        }
    }
}

/// One flight's estimates (and truth, and input rates) as time series.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlightSeries {
    /// Name in the figures' titles.
    pub name: String,
    /// Estimate times since the start of the recording [s].
    pub t_s: Vec<f64>,
    /// Wind NED [m/s].
    pub wind: Vec3Series,
    /// Relative airflow FRD [m/s].
    pub v_air: Vec3Series,
    /// Drag NED [N].
    pub drag: Vec3Series,
    /// Interaction force NED [N].
    pub touch: Vec3Series,
    /// Thrust scale: mean and σ per estimate (NaN where unknown).
    pub thrust_scale: (Vec<f64>, Vec<f64>),
    /// AIRFLOW_HEALTH bits per estimate.
    pub health: Vec<u32>,
    /// Truth, when the recording has it.
    pub truth: Option<TruthSeries>,
    /// Input rates per message type: (time of the 1 s bin's middle [s], messages per s).
    pub rates: Vec<(String, Vec<(f64, f64)>)>,
}

/// The messages that are inputs of the estimator (rates figure).
const INPUTS: [&str; 11] = [
    "ODOMETRY",
    "LOCAL_POSITION_NED",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "HIGHRES_IMU",
    "SCALED_IMU",
    "SCALED_IMU2",
    "RAW_IMU",
    "SERVO_OUTPUT_RAW",
    "ACTUATOR_OUTPUT_STATUS",
    "WHISKER_RAW",
];

impl FlightSeries {
    fn push_report(&mut self, t0_us: u64, r: &Report) {
        let e = &r.estimate;
        self.t_s.push(r.t_us.saturating_sub(t0_us) as f64 * 1e-6);
        self.wind.push(&e.v_wind_w.mean, &e.v_wind_w.cov.diagonal());
        self.v_air.push(&e.v_air_b.mean, &e.v_air_b.cov.diagonal());
        self.drag.push(&e.f_drag_w.mean, &e.f_drag_w.cov.diagonal());
        self.touch
            .push(&e.f_touch_w.mean, &e.f_touch_w.cov.diagonal());
        self.thrust_scale.0.push(e.thrust_scale.0);
        self.thrust_scale.1.push(e.thrust_scale.1);
        self.health.push(r.health);
    }

    /// From a replay of `records` (their first stamp is time 0).
    pub fn from_run(name: impl Into<String>, run: &ReplayRun, records: &[Record]) -> Self {
        let reports = run.reports();
        let t0 = records
            .first()
            .map(|r| r.timestamp_us)
            .or(reports.first().map(|r| r.t_us))
            .unwrap_or(0);
        let mut s = Self {
            name: name.into(),
            ..Self::default()
        };
        for r in &reports {
            s.push_report(t0, r);
        }
        if run.truth.len() >= 2 {
            let mut t = TruthSeries::default();
            for x in &run.truth {
                t.push(
                    truth_time(t0, x),
                    [&x.v_wind_w, &x.v_air_b, &x.f_drag_w, &x.f_touch_w],
                );
            }
            s.truth = Some(t);
        }
        s.rates = input_rates(records, t0);
        s
    }

    /// From a replay's estimate CSV ([`crate::replay::write_csv`]): its first estimate is
    /// time 0; truth from its `truth_…` columns when present.
    pub fn from_csv(path: &Path) -> Result<Self, PlotCommandError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlotCommandError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |line: usize, message: String| PlotCommandError::Csv {
            path: path.to_path_buf(),
            line,
            message,
        };
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .ok_or_else(|| bad(1, "empty file".into()))?
            .split(',')
            .collect();
        let col = |name: &str| header.iter().position(|h| *h == name);
        let need = |name: &str| {
            col(name).ok_or_else(|| {
                bad(
                    1,
                    format!("no column `{name}`: not an estimate CSV of `whiskerd replay`"),
                )
            })
        };
        let axes = |q: &str| -> [String; 3] {
            if q == "v_air_b" {
                ["x", "y", "z"].map(|a| format!("{q}_{a}"))
            } else {
                ["n", "e", "d"].map(|a| format!("{q}_{a}"))
            }
        };
        let t_col = need("time_us")?;
        let h_col = need("health")?;
        let mut q_cols = Vec::new();
        for q in ["v_wind_w", "v_air_b", "f_drag_w", "f_touch_w"] {
            let a = axes(q);
            let mut c = [[0usize; 3]; 2];
            for k in 0..3 {
                c[0][k] = need(&a[k])?;
                c[1][k] = need(&format!("{}_var", a[k]))?;
            }
            q_cols.push(c);
        }
        let ts_cols = col("thrust_scale").zip(col("thrust_scale_sigma"));
        let truth_cols: Option<Vec<[usize; 3]>> = ["v_wind_w", "v_air_b", "f_drag_w", "f_touch_w"]
            .iter()
            .map(|q| {
                let a = axes(q);
                Some([
                    col(&format!("truth_{}", a[0]))?,
                    col(&format!("truth_{}", a[1]))?,
                    col(&format!("truth_{}", a[2]))?,
                ])
            })
            .collect();
        let mut s = Self {
            name: path.display().to_string(),
            ..Self::default()
        };
        let mut truth = TruthSeries::default();
        let mut t0 = None;
        for (i, line) in lines.enumerate() {
            let n = i + 2;
            if line.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = line.split(',').collect();
            if f.len() != header.len() {
                return Err(bad(
                    n,
                    format!("{} fields, the header has {}", f.len(), header.len()),
                ));
            }
            let num = |c: usize| -> Result<f64, PlotCommandError> {
                if f[c].is_empty() {
                    return Ok(f64::NAN);
                }
                f[c].parse::<f64>()
                    .map_err(|_| bad(n, format!("`{}` ({}) is not a number", f[c], header[c])))
            };
            let t_us: u64 = f[t_col]
                .parse()
                .map_err(|_| bad(n, format!("time_us `{}` is not an integer", f[t_col])))?;
            let h: u32 = f[h_col]
                .parse()
                .map_err(|_| bad(n, format!("health `{}` is not an integer", f[h_col])))?;
            let t0 = *t0.get_or_insert(t_us);
            let t_s = t_us.saturating_sub(t0) as f64 * 1e-6;
            s.t_s.push(t_s);
            s.health.push(h);
            let mut v = [Vector3::zeros(); 8];
            for (q, c) in q_cols.iter().enumerate() {
                for k in 0..3 {
                    v[2 * q][k] = num(c[0][k])?;
                    v[2 * q + 1][k] = num(c[1][k])?;
                }
            }
            s.wind.push(&v[0], &v[1]);
            s.v_air.push(&v[2], &v[3]);
            s.drag.push(&v[4], &v[5]);
            s.touch.push(&v[6], &v[7]);
            let (m, sd) = match ts_cols {
                Some((a, b)) => (num(a)?, num(b)?),
                None => (f64::NAN, f64::NAN),
            };
            s.thrust_scale.0.push(m);
            s.thrust_scale.1.push(sd);
            if let Some(tc) = &truth_cols {
                let mut tv = [Vector3::zeros(); 4];
                for (q, c) in tc.iter().enumerate() {
                    for k in 0..3 {
                        tv[q][k] = num(c[k])?;
                    }
                }
                truth.push(t_s, [&tv[0], &tv[1], &tv[2], &tv[3]]);
            }
        }
        if truth_cols.is_some() {
            s.truth = Some(truth);
        }
        Ok(s)
    }

    /// The figures, with their file names.
    pub fn figures(&self) -> Vec<(&'static str, Figure)> {
        let ok: Vec<bool> = self
            .health
            .iter()
            .map(|h| h & health::FILTER_OK != 0)
            .collect();
        let est = |v: &[f64], sd: &[f64], label: &str| {
            let xy: Vec<(f64, f64)> = self
                .t_s
                .iter()
                .zip(v)
                .zip(&ok)
                .map(|((&t, &y), &ok)| (t, if ok { y } else { f64::NAN }))
                .collect();
            let sd: Vec<f64> = sd
                .iter()
                .zip(&ok)
                .map(|(&s, &ok)| if ok { s } else { f64::NAN })
                .collect();
            Series::line(label, xy, colors::ESTIMATE).with_sd(&sd)
        };
        let truth_line = |t: &TruthSeries, v: &[f64]| {
            Series::line(
                "truth",
                t.t_s.iter().copied().zip(v.iter().copied()).collect(),
                colors::TRUTH,
            )
        };
        let vec_panels = |q: &Vec3Series,
                          truth: Option<&[Vec<f64>; 3]>,
                          what: &str,
                          axes: [&str; 3],
                          unit: &str| {
            (0..3)
                .map(|k| {
                    let mut p = Panel::new(format!("{what} {}", axes[k]), "time [s]", unit)
                        .with(est(&q.mean[k], &q.sd[k], "estimate ± 1σ"));
                    if let (Some(t), Some(tv)) = (&self.truth, truth) {
                        p = p.with(truth_line(t, &tv[k]));
                    }
                    p
                })
                .collect::<Vec<_>>()
        };
        let t = self.truth.as_ref();
        let ned = ["north", "east", "down"];
        let frd = ["x (forward)", "y (right)", "z (down)"];
        let title = |what: &str| format!("{}: {what} (estimates with FILTER_OK)", self.name);
        let mut out = vec![
            (
                "wind.png",
                Figure::stacked(
                    title("wind, NED"),
                    vec_panels(&self.wind, t.map(|t| &t.wind), "wind", ned, "m/s"),
                ),
            ),
            (
                "airflow.png",
                Figure::stacked(
                    title("relative airflow, body FRD"),
                    vec_panels(&self.v_air, t.map(|t| &t.v_air), "airflow", frd, "m/s"),
                ),
            ),
        ];
        let drag = vec_panels(&self.drag, t.map(|t| &t.drag), "drag", ned, "N");
        let touch = vec_panels(&self.touch, t.map(|t| &t.touch), "touch", ned, "N");
        let mut forces = Figure::stacked(
            title("drag and interaction force, NED"),
            drag.into_iter()
                .zip(touch)
                .flat_map(|(a, b)| [a, b])
                .collect(),
        );
        forces.columns = 2;
        forces.panel_size = (700, 260);
        out.push(("forces.png", forces));
        out.push((
            "thrust_scale.png",
            Figure::stacked(
                title("thrust scale"),
                vec![
                    Panel::new("thrust scale (real / configured thrust)", "time [s]", "-").with(
                        est(&self.thrust_scale.0, &self.thrust_scale.1, "estimate ± 1σ"),
                    ),
                ],
            ),
        ));
        let bits: [(u32, &str); 10] = [
            (health::FILTER_OK, "FILTER_OK"),
            (health::ODOMETRY_STALE, "ODOMETRY_STALE"),
            (health::MOTORS_STALE, "MOTORS_STALE"),
            (health::IMU_STALE, "IMU_STALE"),
            (health::WHISKERS_STALE, "WHISKERS_STALE"),
            (health::NOT_SEPARABLE, "NOT_SEPARABLE"),
            (health::CONTACT, "CONTACT"),
            (health::RESET, "RESET"),
            (health::ON_GROUND, "ON_GROUND"),
            (health::LATE, "LATE"),
        ];
        let mut names: Vec<String> = bits.iter().map(|b| b.1.to_string()).collect();
        let mut all: Vec<u32> = bits.iter().map(|b| b.0).collect();
        let failed = self.health.iter().fold(0, |a, h| a | h) >> 8 & 0xff;
        for i in 0..8 {
            if failed & (1 << i) != 0 {
                names.push(format!("WHISKER_{i}_FAILED"));
                all.push(health::SENSOR_0_FAILED << i);
            }
        }
        let mut hp = Panel::new("AIRFLOW_HEALTH bits (raised: set)", "time [s]", "");
        for (k, bit) in all.iter().enumerate() {
            let xy = self
                .t_s
                .iter()
                .zip(&self.health)
                .map(|(&t, &h)| (t, k as f64 + if h & bit != 0 { 0.6 } else { 0.0 }))
                .collect();
            hp = hp.with(Series::step("", xy, colors::CYCLE[k % 5]));
        }
        hp.y_names = names;
        hp.y_range = Some((-0.3, all.len() as f64 - 0.1));
        let mut hf = Figure::stacked(format!("{}: estimator health", self.name), vec![hp]);
        hf.panel_size = (1100, 60 + 36 * all.len() as u32);
        out.push(("health.png", hf));
        if !self.rates.is_empty() {
            let mut p = Panel::new("inputs per second (1 s bins)", "time [s]", "messages/s");
            for (k, (name, xy)) in self.rates.iter().enumerate() {
                p = p.with(Series::step(name.clone(), xy.clone(), colors::CYCLE[k % 6]));
            }
            let mut f = Figure::stacked(format!("{}: input rates", self.name), vec![p]);
            f.panel_size = (1100, 420);
            out.push(("rates.png", f));
        }
        out
    }
}

fn truth_time(t0_us: u64, x: &TruthSample) -> f64 {
    x.t_us.saturating_sub(t0_us) as f64 * 1e-6
}

/// Messages per second of each input type ([`INPUTS`]) in 1 s bins from `t0_us`;
/// WHISKER_RAW per sensor (its count divided by the number of sensors seen).
pub fn input_rates(records: &[Record], t0_us: u64) -> Vec<(String, Vec<(f64, f64)>)> {
    use mavlink_core::Message as _;
    let Some(last) = records.iter().map(|r| r.timestamp_us).max() else {
        return Vec::new();
    };
    let bins = (last.saturating_sub(t0_us) / 1_000_000) as usize;
    let mut counts: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let mut sensors = std::collections::BTreeSet::new();
    for r in records {
        let name = r.message.message_name();
        if !INPUTS.contains(&name) {
            continue;
        }
        if let MavMessage::WHISKER_RAW(m) = &r.message {
            sensors.insert(m.sensor_id);
        }
        let b = (r.timestamp_us.saturating_sub(t0_us) / 1_000_000) as usize;
        if b < bins {
            counts.entry(name).or_insert_with(|| vec![0.0; bins])[b] += 1.0;
        }
    }
    counts
        .into_iter()
        .map(|(name, c)| {
            let (label, div) = if name == "WHISKER_RAW" {
                (
                    format!("WHISKER_RAW (per sensor, {})", sensors.len()),
                    sensors.len().max(1) as f64,
                )
            } else {
                (name.to_string(), 1.0)
            };
            let xy = c
                .iter()
                .enumerate()
                .map(|(i, n)| (i as f64 + 0.5, n / div))
                .collect();
            (label, xy)
        })
        .collect()
}

/// For a recording holding the daemon's own AIRFLOW_ESTIMATE messages: whether the replay
/// gave every one of them byte for byte (matched by time; NaN fields of an estimate before
/// initialization compare equal as bytes).
pub fn reproduces_recording(run: &ReplayRun) -> Option<bool> {
    if run.recorded_estimates.is_empty() {
        return None;
    }
    let bytes = |m: &crate::dialect::AIRFLOW_ESTIMATE_DATA| {
        crate::link::framing::encode_v2(
            mavlink_core::MavHeader::default(),
            &MavMessage::AIRFLOW_ESTIMATE(m.clone()),
        )
    };
    let replayed: BTreeMap<u64, Vec<u8>> = run
        .estimate_messages()
        .iter()
        .map(|m| (m.time_usec, bytes(m)))
        .collect();
    Some(
        run.recorded_estimates
            .iter()
            .all(|m| replayed.get(&m.time_usec) == Some(&bytes(m))),
    )
}

/// What `whiskerd plot` did.
#[derive(Debug, Clone)]
pub struct PlotSummary {
    /// The figures written.
    pub files: Vec<PathBuf>,
    /// Estimates plotted.
    pub estimates: usize,
    /// For a recording holding the daemon's own AIRFLOW_ESTIMATE messages: whether the
    /// replay reproduced them exactly (else the configuration differs from the flight's).
    pub reproduces_recording: Option<bool>,
    /// Whether truth was overlaid.
    pub truth: bool,
}

/// `whiskerd plot INPUT --out DIR`: a `.csv` input is a replay's estimate CSV; anything
/// else a recording, replayed with `cfg` and `offsets`.
pub fn command(
    input: &Path,
    out: &Path,
    cfg: &Config,
    offsets: &[[f64; 2]],
) -> Result<PlotSummary, PlotCommandError> {
    let name = input.file_name().map_or_else(
        || input.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let (mut series, reproduces) = if input.extension().is_some_and(|e| e == "csv") {
        (FlightSeries::from_csv(input)?, None)
    } else {
        let records = crate::replay::read_files(&[input.to_path_buf()])?;
        let mut progress =
            crate::progress::Progress::new("replaying", records.len() as u64, "records");
        let run = crate::replay::run_records_progress(cfg, offsets, &records, &mut progress)?;
        progress.finish();
        let reproduces = reproduces_recording(&run);
        (
            FlightSeries::from_run(name.clone(), &run, &records),
            reproduces,
        )
    };
    series.name = name;
    if series.t_s.is_empty() {
        return Err(PlotCommandError::Empty(input.to_path_buf()));
    }
    std::fs::create_dir_all(out).map_err(|source| PlotCommandError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut files = Vec::new();
    for (file, fig) in series.figures() {
        let path = out.join(file);
        fig.save(&path)?;
        files.push(path);
    }
    Ok(PlotSummary {
        files,
        estimates: series.t_s.len(),
        reproduces_recording: reproduces,
        truth: series.truth.is_some(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_of_a_replay() {
        let dir = std::env::temp_dir().join(format!("whiskerd-plot-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("est.csv");
        std::fs::write(
            &path,
            "time_us,health,airflow_source,v_wind_w_n,v_wind_w_e,v_wind_w_d,v_wind_w_n_var,v_wind_w_e_var,v_wind_w_d_var,\
v_air_b_x,v_air_b_y,v_air_b_z,v_air_b_x_var,v_air_b_y_var,v_air_b_z_var,\
f_drag_w_n,f_drag_w_e,f_drag_w_d,f_drag_w_n_var,f_drag_w_e_var,f_drag_w_d_var,\
f_touch_w_n,f_touch_w_e,f_touch_w_d,f_touch_w_n_var,f_touch_w_e_var,f_touch_w_d_var,thrust_scale,thrust_scale_sigma,\
truth_v_wind_w_n,truth_v_wind_w_e,truth_v_wind_w_d,truth_v_air_b_x,truth_v_air_b_y,truth_v_air_b_z,\
truth_f_drag_w_n,truth_f_drag_w_e,truth_f_drag_w_d,truth_f_touch_w_n,truth_f_touch_w_e,truth_f_touch_w_d\n\
1000000,1,0,1,2,3,4,9,16,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0.9,0.01,1.5,0,0,0,0,0,0,0,0,0,0,0\n\
1500000,65537,0,1,2,3,4,9,16,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0.9,0.01,,,,,,,,,,,,\n",
        )
        .unwrap();
        let s = FlightSeries::from_csv(&path).unwrap();
        assert_eq!(s.t_s, vec![0.0, 0.5]);
        assert_eq!(s.wind.mean[1], vec![2.0, 2.0]);
        assert_eq!(s.wind.sd[2], vec![4.0, 4.0]);
        assert_eq!(s.health, vec![1, 65537]);
        assert_eq!(s.thrust_scale.0, vec![0.9, 0.9]);
        let t = s.truth.as_ref().unwrap();
        assert_eq!(t.wind[0][0], 1.5);
        assert!(t.wind[0][1].is_nan());
        let figs = s.figures();
        let names: Vec<&str> = figs.iter().map(|f| f.0).collect();
        assert_eq!(
            names,
            [
                "wind.png",
                "airflow.png",
                "forces.png",
                "thrust_scale.png",
                "health.png"
            ]
        );
        // Broken input: a clear error with the line.
        std::fs::write(&path, "time_us,health\n1,2\n").unwrap();
        let e = FlightSeries::from_csv(&path).unwrap_err().to_string();
        assert!(e.contains(":1: no column `v_wind_w_n`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
