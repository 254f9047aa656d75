//! Whisker aiding source: the deflection angles of all present sensors, fused together
//! through the unscented transform of `eq:rel_airflow_in_body`,
//! `eq:rel_airflow_whisker_in_whisker_frame` and `eq:whisker_measurement`.
//!
//! Beyond the paper (issue 7): the propeller wash at each sensor
//! ([`crate::model::WhiskerGeometry::deflection_in_wash`], coefficient `whiskers[i].wash_coeff`)
//! from the held thrust times the mean thrust scale, and a deflection noise that grows
//! with the predicted deflection, `σ_i² = r_theta² + (r_theta_rel |θ̂_i|)²`.

use super::filter::{Source, WindForceFilter, WHISKER_REJECTIONS_BEFORE_RESET};
use super::state::idx;
use super::types::{EstimatorError, UpdateOutcome, WhiskerAngles, MAX_WHISKERS};
use crate::model::{airflow_in_falloff_b, relative_airflow_b};
use nalgebra::SVector;

impl WindForceFilter {
    /// Fuses the whisker angles sampled at `t_us` (predicting there first). Any subset of
    /// the configured sensors may be present; none present is `Skipped`.
    pub fn update_whiskers(
        &mut self,
        t_us: u64,
        angles: &WhiskerAngles,
    ) -> Result<UpdateOutcome, EstimatorError> {
        self.check_running()?;
        let mut slots = [0usize; MAX_WHISKERS];
        let mut n = 0;
        for (i, th) in angles.theta.iter().enumerate() {
            if let Some(th) = th {
                if i >= self.n_whiskers {
                    self.counters.whiskers.rejected_invalid += 1;
                    return Err(EstimatorError::UnknownWhisker {
                        slot: i,
                        configured: self.n_whiskers,
                    });
                }
                if !th.iter().all(|x| x.is_finite()) {
                    self.counters.whiskers.rejected_invalid += 1;
                    return Err(EstimatorError::InvalidInput {
                        what: "whisker angle",
                    });
                }
                slots[n] = i;
                n += 1;
            }
        }
        self.advance_for_update(t_us, Source::Whiskers)?;
        if n == 0 {
            return Ok(UpdateOutcome::Skipped);
        }
        let mut out = self.whisker_update_sized(angles, &slots[..n], 1.0)?;
        if let UpdateOutcome::Gated { nis, threshold, .. } = out {
            self.whiskers_gated_in_a_row += 1;
            if self.whiskers_gated_in_a_row >= WHISKER_REJECTIONS_BEFORE_RESET {
                // Persistent rejection: fuse with the noise inflated so that the
                // innovation sits inside the gate (a soft gate), pulling the drifted
                // wind back towards what the whiskers see.
                let scale = 2.0 * nis / threshold;
                self.counters.whisker_soft_fusions += 1;
                out = self.whisker_update_sized(angles, &slots[..n], scale)?;
            }
        }
        if matches!(out, UpdateOutcome::Fused { .. }) {
            self.whiskers_gated_in_a_row = 0;
            self.last_separating_fusion_us = Some(self.t_us);
        }
        Ok(out)
    }

    /// The usual four sensors fit the 8-row update; more use the full size.
    fn whisker_update_sized(
        &mut self,
        angles: &WhiskerAngles,
        slots: &[usize],
        r_scale: f64,
    ) -> Result<UpdateOutcome, EstimatorError> {
        if slots.len() <= 4 {
            self.whisker_update::<8>(angles, slots, r_scale)
        } else {
            self.whisker_update::<{ 2 * MAX_WHISKERS }>(angles, slots, r_scale)
        }
    }

    fn whisker_update<const M: usize>(
        &mut self,
        angles: &WhiskerAngles,
        slots: &[usize],
        r_scale: f64,
    ) -> Result<UpdateOutcome, EstimatorError> {
        let geo = self.whiskers;
        // Real thrust per rotor for the wash: the held f_cmd times the mean thrust scale
        // (the scale's σ of ~1 % moves the wash by 0.5 %, so h is taken at the mean and
        // does not depend on the scale's sigma points).
        let per_rotor = (self.held_control().f_cmd * self.x.thrust_scale).max(0.0)
            / self.rotors.len().max(1) as f64;
        let v_inf_mean = relative_airflow_b(&self.x.q_wb, &self.x.v_wind_w, &self.x.v_w);
        let mut z = SVector::<f64, M>::zeros();
        let mut r = SVector::<f64, M>::repeat(1.0);
        for (j, &i) in slots.iter().enumerate() {
            let th = angles.theta[i].unwrap_or_default();
            z[2 * j] = th.x;
            z[2 * j + 1] = th.y;
            let mut var = self.r_theta_var;
            if self.r_theta_rel_sq > 0.0 {
                let pred = geo[i].deflection_in_wash(&v_inf_mean, &self.x.omega_b, per_rotor);
                var += self.r_theta_rel_sq * pred.norm_squared();
            }
            if self.wind_gradient > 0.0 {
                // Representativeness (`filter.wind_gradient`): the wind at the sensor
                // differs from the CoM's by σ_v = g |r_S_b| |v_wind|; σ_θ = 2 c |v_∞| σ_v.
                let sigma_v = self.wind_gradient * geo[i].r_s_b.norm() * self.x.v_wind_w.norm();
                let sigma_th = 2.0 * geo[i].coeff * v_inf_mean.norm() * sigma_v;
                var += sigma_th * sigma_th;
            }
            r[2 * j] = var * r_scale;
            r[2 * j + 1] = var * r_scale;
        }
        let mut sel = [0usize; MAX_WHISKERS];
        sel[..slots.len()].copy_from_slice(slots);
        let n = slots.len();
        // θ depends on the attitude, v, ω, the wind and, while it adapts, the wind's
        // fall-off (not on p or f_touch). A held fall-off enters at its mean, as a known
        // constant: its σ (the prior's, in weak wind) must not inflate the whisker noise.
        let falloff = self.process.spread.is_some();
        let adapting = self.wind_falloff_adapting();
        let held_falloff = self.x.wind_falloff;
        let depends = [idx::ATT, idx::OMEGA, idx::V, idx::V_WIND, idx::WIND_FALLOFF];
        let depends = &depends[..if adapting { 5 } else { 4 }];
        self.ut_update::<M>(Source::Whiskers, &z, &r, 2 * n, depends, move |x| {
            let v_inf_b = relative_airflow_b(&x.q_wb, &x.v_wind_w, &x.v_w);
            let fall = match (falloff, adapting) {
                (false, _) => 0.0,
                (true, true) => x.wind_falloff,
                (true, false) => held_falloff,
            };
            // The wind and its direction in body axes, once for all sensors (none for a
            // uniform wind).
            let (v_wind_b, w_hat_b) = if fall == 0.0 {
                (nalgebra::Vector3::zeros(), nalgebra::Vector3::zeros())
            } else {
                let w = x.q_wb.inverse_transform_vector(&x.v_wind_w);
                let s = w.norm();
                (w, if s > 0.0 { w / s } else { w })
            };
            let mut out = SVector::<f64, M>::zeros();
            for (j, &i) in sel[..n].iter().enumerate() {
                // The wind where the fins are (`filter.wind_falloff`; uniform: v_inf_b).
                let v_inf_i = if fall == 0.0 {
                    v_inf_b
                } else {
                    airflow_in_falloff_b(&v_inf_b, &v_wind_b, &w_hat_b, fall, &geo[i].r_air_b)
                };
                let th = geo[i].deflection_in_wash(&v_inf_i, &x.omega_b, per_rotor);
                out[2 * j] = th.x;
                out[2 * j + 1] = th.y;
            }
            out
        })
    }
}
