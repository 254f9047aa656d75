//! Pipeline outputs → the MAVLink messages the daemon publishes (and the replay writes):
//! WIND_COV, WIND, DEBUG_VECT "F_TOUCH"/"F_DRAG"/"V_AIR", AIRFLOW_ESTIMATE, STATUSTEXT.
//! One function for both, so a replay produces the messages the daemon sent.

use super::types::{health, AirflowSource, Output, Report};
use crate::dialect::{self as d, MavMessage};
use crate::link::outputs::{
    airflow_estimate, debug_vect, wind, wind_cov, AirflowReport, DebugVector, StatusTextBuilder,
    WindReport, WindVariability,
};

/// State of the publisher (wind variability tracker, STATUSTEXT ids).
#[derive(Debug, Clone, Default)]
pub struct Publisher {
    variability: WindVariability,
    last_t_us: Option<u64>,
    text: StatusTextBuilder,
}

/// AIRFLOW_ESTIMATE of a report (variances are the covariance diagonals).
pub fn airflow_message(r: &Report) -> MavMessage {
    let e = &r.estimate;
    let source = match r.airflow_source {
        AirflowSource::None => d::AirflowSource::AIRFLOW_SOURCE_NONE,
        AirflowSource::WhiskerModel => d::AirflowSource::AIRFLOW_SOURCE_WHISKER_MODEL,
        AirflowSource::Lstm => d::AirflowSource::AIRFLOW_SOURCE_LSTM,
    };
    airflow_estimate(&AirflowReport {
        time_usec: r.t_us,
        v_wind_w: e.v_wind_w.mean,
        var_wind_w: e.v_wind_w.cov.diagonal(),
        v_air_b: e.v_air_b.mean,
        var_air_b: e.v_air_b.cov.diagonal(),
        f_drag_w: e.f_drag_w.mean,
        var_drag_w: e.f_drag_w.cov.diagonal(),
        f_touch_w: e.f_touch_w.mean,
        var_touch_w: e.f_touch_w.cov.diagonal(),
        source,
        health: d::AirflowHealth::from_bits_truncate(r.health),
    })
}

impl Publisher {
    /// A publisher.
    pub fn new() -> Self {
        Self::default()
    }

    /// The messages for one pipeline output. Estimates always give AIRFLOW_ESTIMATE (with
    /// the health bits); WIND_COV, WIND and the DEBUG_VECTs only when the filter is OK.
    pub fn messages(&mut self, o: &Output) -> Vec<MavMessage> {
        match o {
            Output::Estimate(r) => {
                let mut out = Vec::with_capacity(6);
                if r.is_ok() {
                    let e = &r.estimate;
                    let dt = self
                        .last_t_us
                        .map_or(0.0, |l| r.t_us.saturating_sub(l) as f64 * 1e-6);
                    self.last_t_us = Some(r.t_us);
                    let variability = self.variability.update(&e.v_wind_w.mean, dt);
                    out.push(wind_cov(&WindReport {
                        time_usec: r.t_us,
                        v_wind_w: e.v_wind_w.mean,
                        cov_wind_w: e.v_wind_w.cov,
                        variability,
                        // Altitude above the local origin (NED down is negative up).
                        wind_alt_m: -e.p_w.z,
                    }));
                    out.push(wind(&e.v_wind_w.mean));
                    out.push(debug_vect(DebugVector::FTouch, r.t_us, &e.f_touch_w.mean));
                    out.push(debug_vect(DebugVector::FDrag, r.t_us, &e.f_drag_w.mean));
                    out.push(debug_vect(DebugVector::VAir, r.t_us, &e.v_air_b.mean));
                }
                out.push(airflow_message(r));
                out
            }
            Output::Contact {
                active, f_touch_w, ..
            } => {
                let text = if *active {
                    format!("whiskerd: contact detected, {:.1} N", f_touch_w.norm())
                } else {
                    "whiskerd: contact ended".to_string()
                };
                let sev = if *active {
                    d::MavSeverity::MAV_SEVERITY_WARNING
                } else {
                    d::MavSeverity::MAV_SEVERITY_INFO
                };
                self.text.build(sev, &text)
            }
            Output::Health { old, new, .. } => {
                let mask = !(health::CONTACT | health::RESET);
                let (set, cleared) = ((new & !old) & mask, (old & !new) & mask);
                let mut parts = Vec::new();
                if set != 0 {
                    parts.push(health::describe(set));
                }
                if cleared != 0 {
                    parts.push(format!("recovered: {}", health::describe(cleared)));
                }
                let sev = if set & !health::FILTER_OK != 0 || cleared & health::FILTER_OK != 0 {
                    d::MavSeverity::MAV_SEVERITY_WARNING
                } else {
                    d::MavSeverity::MAV_SEVERITY_INFO
                };
                self.text
                    .build(sev, &format!("whiskerd: {}", parts.join("; ")))
            }
        }
    }
}
