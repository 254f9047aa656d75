//! Reference paths flown on a real autopilot as moving position targets.

use nalgebra::{Vector2, Vector3};

/// A square flown at constant speed, counter-clockwise seen from above in NED
/// (north, then east, then south, then west), from its first corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Square {
    /// First corner, north/east [m].
    pub start_ne: Vector2<f64>,
    /// Side length [m].
    pub side: f64,
    /// Ground speed along each side [m/s].
    pub speed: f64,
}

impl Square {
    /// Time to fly it once [s].
    pub fn duration(&self) -> f64 {
        4.0 * self.side / self.speed
    }

    /// Target position and velocity (north/east) at `t` seconds from the start; held at
    /// the first corner (velocity zero) after `laps` laps.
    pub fn at(&self, t: f64, laps: u32) -> (Vector2<f64>, Vector2<f64>) {
        let total = self.duration() * f64::from(laps);
        if !(0.0..total).contains(&t) {
            return (self.start_ne, Vector2::zeros());
        }
        let leg_t = self.side / self.speed;
        let s = t % self.duration();
        let leg = (s / leg_t).floor() as usize % 4;
        let along = (s - leg as f64 * leg_t) * self.speed;
        let dirs = [
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
            Vector2::new(-1.0, 0.0),
            Vector2::new(0.0, -1.0),
        ];
        let mut corner = self.start_ne;
        for d in &dirs[..leg] {
            corner += d * self.side;
        }
        (corner + dirs[leg] * along, dirs[leg] * self.speed)
    }
}

/// Circles at a sequence of ground speeds with a vertical heave, the drag identification
/// flight of the integrator's guide: clockwise seen from above (north towards east),
/// starting at rest from the point `radius` north of `center_ne`. The speed changes
/// between segments at `accel`; the heave is sinusoidal about `z` (NED, negative up)
/// while the segments last. Stepped in time: [`Self::step`] advances it.
#[derive(Debug, Clone, PartialEq)]
pub struct Circles {
    /// Centre, north/east [m].
    pub center_ne: Vector2<f64>,
    /// Radius [m].
    pub radius: f64,
    /// Ground speed of each segment [m/s].
    pub speeds: Vec<f64>,
    /// Duration of each segment [s] (the ramp into it included).
    pub segment_s: f64,
    /// Tangential acceleration between segments [m/s²].
    pub accel: f64,
    /// Height of the circles (NED z) [m].
    pub z: f64,
    /// Heave amplitude [m] and period [s].
    pub heave: (f64, f64),
}

/// Where a [`Circles`] flight is.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CirclesState {
    /// Time since the start [s].
    pub t: f64,
    /// Angle on the circle from north towards east [rad].
    pub angle: f64,
    /// Current ground speed [m/s].
    pub speed: f64,
}

impl Circles {
    /// Duration of the speed segments [s]; after them the speed ramps down to 0.
    pub fn duration(&self) -> f64 {
        self.segment_s * self.speeds.len() as f64
    }

    /// Advances `st` by `dt` seconds; false once the segments are over and the speed is
    /// back to zero.
    pub fn step(&self, st: &mut CirclesState, dt: f64) -> bool {
        let seg = (st.t / self.segment_s).floor() as usize;
        let want = self.speeds.get(seg).copied().unwrap_or(0.0);
        let dv = (want - st.speed).clamp(-self.accel * dt, self.accel * dt);
        st.speed += dv;
        st.angle += st.speed * dt / self.radius;
        st.t += dt;
        seg < self.speeds.len() || st.speed > 0.0
    }

    /// Target position and velocity (NED) of state `st`.
    pub fn target(&self, st: &CirclesState) -> (Vector3<f64>, Vector3<f64>) {
        let (s, c) = st.angle.sin_cos();
        let (a, period) = self.heave;
        let w = std::f64::consts::TAU / period;
        // The heave fades in and out with the speed segments (no step at the start).
        let on = st.t > 0.0 && st.t < self.duration();
        let (z, vz) = if on {
            (self.z + a * (w * st.t).sin(), a * w * (w * st.t).cos())
        } else {
            (self.z, 0.0)
        };
        let p = self.center_ne + Vector2::new(c, s) * self.radius;
        let v = Vector2::new(-s, c) * st.speed;
        (Vector3::new(p.x, p.y, z), Vector3::new(v.x, v.y, vz))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_corners_speed_and_closure() {
        let sq = Square {
            start_ne: Vector2::new(1.0, -2.0),
            side: 10.0,
            speed: 2.0,
        };
        assert_eq!(sq.duration(), 20.0);
        let close = |a: Vector2<f64>, b: Vector2<f64>| (a - b).norm() < 1e-9;
        let (p, v) = sq.at(0.0, 1);
        assert!(close(p, sq.start_ne) && close(v, Vector2::new(2.0, 0.0)));
        let (p, v) = sq.at(5.0, 1);
        assert!(close(p, Vector2::new(11.0, -2.0)) && close(v, Vector2::new(0.0, 2.0)));
        let (p, _) = sq.at(12.5, 1);
        assert!(close(p, Vector2::new(6.0, 8.0)));
        let (p, v) = sq.at(17.5, 1);
        assert!(close(p, Vector2::new(1.0, 3.0)) && close(v, Vector2::new(0.0, -2.0)));
        // Continuous at every corner, and speed `speed` everywhere along it.
        for k in 1..8 {
            let t = k as f64 * 5.0;
            let (a, _) = sq.at(t - 1e-6, 2);
            let (b, _) = sq.at(t + 1e-6, 2);
            assert!((a - b).norm() < 1e-5, "jump at {t}");
        }
        for i in 0..400 {
            let (_, v) = sq.at(i as f64 * 0.1, 2);
            assert!((v.norm() - 2.0).abs() < 1e-12);
        }
        // Held at the start after the laps.
        let (p, v) = sq.at(40.0, 2);
        assert!(close(p, sq.start_ne) && v.norm() == 0.0);
    }

    #[test]
    fn circles_speeds_radius_and_heave() {
        let c = Circles {
            center_ne: Vector2::new(2.0, 1.0),
            radius: 5.0,
            speeds: vec![1.0, 3.0],
            segment_s: 10.0,
            accel: 1.0,
            z: -5.0,
            heave: (0.4, 4.0),
        };
        let mut st = CirclesState::default();
        let (p0, v0) = c.target(&st);
        assert!((p0 - Vector3::new(7.0, 1.0, -5.0)).norm() < 1e-12 && v0.norm() == 0.0);
        let dt = 0.01;
        let mut n = 0;
        let mut max_dv: f64 = 0.0;
        let mut prev = 0.0;
        while c.step(&mut st, dt) {
            n += 1;
            let (p, v) = c.target(&st);
            // On the circle, moving along it at the state's speed.
            assert!(((p.xy() - c.center_ne).norm() - 5.0).abs() < 1e-9);
            assert!((v.xy().norm() - st.speed).abs() < 1e-9);
            assert!(v.xy().dot(&(p.xy() - c.center_ne)).abs() < 1e-9);
            max_dv = max_dv.max((st.speed - prev).abs() / dt);
            prev = st.speed;
            // Each segment reaches its speed within its ramp (1 s, 2 s).
            if (st.t - 5.0).abs() < dt / 2.0 {
                assert!((st.speed - 1.0).abs() < 1e-9);
            }
            if (st.t - 15.0).abs() < dt / 2.0 {
                assert!((st.speed - 3.0).abs() < 1e-9);
            }
            if (st.t - 13.0).abs() < dt / 2.0 {
                // sin(2π 13/4) = 1: the heave's lowest point (NED z largest).
                assert!((p.z - (-5.0 + 0.4)).abs() < 1e-6, "{p}");
            }
        }
        assert!(max_dv <= 1.0 + 1e-9);
        // Ramped down to rest within 3 s after 20 s (one step late at most: the time
        // accumulates in steps of dt).
        assert!(st.t <= 23.0 + 2.0 * dt && st.speed == 0.0, "{st:?}");
        assert!(n > 2000);
    }
}
