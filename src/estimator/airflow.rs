//! Body-airflow aiding source: a direct measurement of `v_inf_b` (the LSTM's output in the
//! paper's learning-based approach), fused through the unscented transform of
//! `eq:rel_airflow_in_body`.

use super::filter::{Source, WindForceFilter};
use super::state::idx;
use super::types::{AirflowMeasurement, EstimatorError, UpdateOutcome};
use crate::model::relative_airflow_b;
use nalgebra::Vector3;

impl WindForceFilter {
    /// Fuses a body-airflow measurement taken at `t_us` (predicting there first).
    pub fn update_airflow(
        &mut self,
        t_us: u64,
        m: &AirflowMeasurement,
    ) -> Result<UpdateOutcome, EstimatorError> {
        self.check_running()?;
        let sigma = m.sigma.unwrap_or_else(|| self.r_airflow_var.map(f64::sqrt));
        if !m.v_air_b.iter().all(|x| x.is_finite())
            || !sigma.iter().all(|s| s.is_finite() && *s > 0.0)
        {
            self.counters.airflow.rejected_invalid += 1;
            return Err(EstimatorError::InvalidInput {
                what: "airflow measurement",
            });
        }
        self.advance_for_update(t_us, Source::Airflow)?;
        let r: Vector3<f64> = sigma.map(|s| s * s);
        // v_inf_b depends on the attitude, v and the wind only.
        let depends = [idx::ATT, idx::V, idx::V_WIND];
        let out = self.ut_update::<3>(Source::Airflow, &m.v_air_b, &r, 3, &depends, |x| {
            relative_airflow_b(&x.q_wb, &x.v_wind_w, &x.v_w)
        })?;
        if matches!(out, UpdateOutcome::Fused { .. }) {
            self.last_separating_fusion_us = Some(self.t_us);
        }
        Ok(out)
    }
}
