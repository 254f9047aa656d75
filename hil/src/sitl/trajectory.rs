//! Reference paths flown on a real autopilot as moving position targets.

use nalgebra::Vector2;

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
}
