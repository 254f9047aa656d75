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
                // FILTER_OK is good news; every other bit is a problem (or, ON_GROUND, a
                // phase). CONTACT and RESET have messages of their own.
                let ok = health::FILTER_OK;
                let mask = !(health::CONTACT | health::RESET | ok);
                let (set, cleared) = ((new & !old) & mask, (old & !new) & mask);
                let mut parts = Vec::new();
                if old & ok != 0 && new & ok == 0 {
                    parts.push("estimate not valid".to_string());
                }
                if old & ok == 0 && new & ok != 0 {
                    parts.push("estimate valid".to_string());
                }
                if set != 0 {
                    parts.push(health::describe(set));
                }
                if cleared != 0 {
                    parts.push(format!("recovered: {}", health::describe(cleared)));
                }
                if parts.is_empty() {
                    return Vec::new();
                }
                let problem = set & !health::ON_GROUND != 0 || (old & ok != 0 && new & ok == 0);
                let sev = if problem {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The STATUSTEXT of a health change: its severity and its whole text.
    fn text_of(old: u32, new: u32) -> (d::MavSeverity, String) {
        let msgs = Publisher::new().messages(&Output::Health { t_us: 0, old, new });
        let mut text = Vec::new();
        let mut sev = None;
        for m in msgs {
            let MavMessage::STATUSTEXT(s) = m else {
                panic!("not a STATUSTEXT: {m:?}")
            };
            sev = Some(s.severity);
            text.extend(s.text.iter().take_while(|b| **b != 0));
        }
        (sev.unwrap(), String::from_utf8(text).unwrap())
    }

    #[test]
    fn health_changes_say_what_was_lost_and_what_recovered() {
        use d::MavSeverity::{MAV_SEVERITY_INFO as INFO, MAV_SEVERITY_WARNING as WARN};
        let lost = health::ODOMETRY_STALE | health::MOTORS_STALE;
        assert_eq!(
            text_of(health::FILTER_OK, lost),
            (
                WARN,
                "whiskerd: estimate not valid; odometry stale, motors stale".into()
            )
        );
        assert_eq!(
            text_of(lost, health::FILTER_OK),
            (
                INFO,
                "whiskerd: estimate valid; recovered: odometry stale, motors stale".into()
            )
        );
        // Landing is a phase, not a problem; taking off makes the estimate valid.
        assert_eq!(
            text_of(health::FILTER_OK, health::ON_GROUND),
            (WARN, "whiskerd: estimate not valid; on the ground".into())
        );
        assert_eq!(
            text_of(health::ON_GROUND, health::FILTER_OK),
            (
                INFO,
                "whiskerd: estimate valid; recovered: on the ground".into()
            )
        );
        assert_eq!(
            text_of(0, health::ON_GROUND),
            (INFO, "whiskerd: on the ground".into())
        );
        // Contact and reset have messages of their own.
        assert!(Publisher::new()
            .messages(&Output::Health {
                t_us: 0,
                old: health::FILTER_OK,
                new: health::FILTER_OK | health::CONTACT
            })
            .is_empty());
    }
}
