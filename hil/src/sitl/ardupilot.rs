//! ArduCopter's flight sequence from a script, over a [`Gcs`]: GUIDED, arm (with
//! `ARMING_CHECK 0`), MAV_CMD_NAV_TAKEOFF, position targets with velocity feed-forward
//! (SET_POSITION_TARGET_LOCAL_NED), LAND until it disarms.

use std::time::{Duration, Instant};

use nalgebra::Vector3;
use whiskerd::dialect::{self as d, MavMessage};

use super::gcs::Gcs;
use super::trajectory::Square;
use super::SitlError;

/// ArduCopter's GUIDED mode number.
pub const MODE_GUIDED: f32 = 4.0;
/// ArduCopter's LAND mode number.
pub const MODE_LAND: f32 = 9.0;

/// The latest LOCAL_POSITION_NED heard: position and velocity (NED).
pub fn local_position(gcs: &Gcs) -> Option<(Vector3<f64>, Vector3<f64>)> {
    gcs.log.iter().rev().find_map(|h| match &h.message {
        MavMessage::LOCAL_POSITION_NED(p) => Some((
            Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)),
            Vector3::new(f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)),
        )),
        _ => None,
    })
}

/// Whether the latest HEARTBEAT from the autopilot says armed.
pub fn armed(gcs: &Gcs) -> Option<bool> {
    let (sys, comp) = gcs.target();
    gcs.log.iter().rev().find_map(|h| match &h.message {
        MavMessage::HEARTBEAT(b)
            if h.header.system_id == u32::from(sys) && h.header.component_id == comp =>
        {
            Some(
                b.base_mode
                    .contains(d::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            )
        }
        _ => None,
    })
}

/// Waits until the EKF has an origin and sends LOCAL_POSITION_NED (about 40 s of
/// simulated time after a wiped start); asks for it at `hz` first.
pub fn wait_position(gcs: &mut Gcs, hz: f64, timeout: Duration) -> Result<(), SitlError> {
    gcs.set_interval(32, hz)?; // LOCAL_POSITION_NED
    gcs.wait_for(timeout, "LOCAL_POSITION_NED (EKF origin)", |h| {
        matches!(h.message, MavMessage::LOCAL_POSITION_NED(_)).then_some(())
    })
}

/// Sets a flight mode (MAV_CMD_DO_SET_MODE with a custom mode).
pub fn set_mode(gcs: &mut Gcs, mode: f32) -> Result<(), SitlError> {
    gcs.command(
        d::MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, mode, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// GUIDED, arm, take off to `alt` m above the origin; returns once within 0.3 m of it.
pub fn guided_takeoff(gcs: &mut Gcs, alt: f64, timeout: Duration) -> Result<(), SitlError> {
    set_mode(gcs, MODE_GUIDED)?;
    gcs.command(
        d::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )?;
    gcs.command(
        d::MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt as f32],
    )?;
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        gcs.pump(Duration::from_millis(100));
        if local_position(gcs).is_some_and(|(p, _)| -p.z > alt - 0.3) {
            return Ok(());
        }
    }
    Err(SitlError::Timeout(
        timeout.as_secs_f64(),
        format!("take-off to {alt} m"),
    ))
}

/// One SET_POSITION_TARGET_LOCAL_NED: position and velocity feed-forward (NED), no
/// acceleration, yaw or yaw rate.
pub fn position_target(gcs: &mut Gcs, p_w: Vector3<f64>, v_w: Vector3<f64>) {
    // Ignore ax, ay, az (bits 6-8), yaw (10), yaw rate (11).
    const MASK: u16 = 0b1101_1100_0000;
    let (sys, comp) = gcs.target();
    let ms = (gcs.now() * 1e3) as u32;
    gcs.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        d::SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: ms,
            x: p_w.x as f32,
            y: p_w.y as f32,
            z: p_w.z as f32,
            vx: v_w.x as f32,
            vy: v_w.y as f32,
            vz: v_w.z as f32,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            type_mask: d::PositionTargetTypemask::from_bits_truncate(MASK),
            target_system: sys,
            target_component: comp,
            coordinate_frame: d::MavFrame::MAV_FRAME_LOCAL_NED,
        },
    ));
}

/// Flies `square` `laps` times at height `z` (NED, negative up), a target every 100 ms,
/// then holds its first corner for `settle` seconds.
pub fn fly_square(
    gcs: &mut Gcs,
    square: &Square,
    z: f64,
    laps: u32,
    settle: f64,
) -> Result<(), SitlError> {
    let t0 = gcs.now();
    let total = square.duration() * f64::from(laps) + settle;
    loop {
        let t = gcs.now() - t0;
        if t >= total {
            return Ok(());
        }
        let (p, v) = square.at(t, laps);
        position_target(gcs, Vector3::new(p.x, p.y, z), Vector3::new(v.x, v.y, 0.0));
        gcs.pump(Duration::from_millis(100));
    }
}

/// LAND, then waits until the autopilot disarms.
pub fn land(gcs: &mut Gcs, timeout: Duration) -> Result<(), SitlError> {
    set_mode(gcs, MODE_LAND)?;
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        gcs.pump(Duration::from_millis(200));
        if armed(gcs) == Some(false) {
            return Ok(());
        }
    }
    Err(SitlError::Timeout(
        timeout.as_secs_f64(),
        "disarm after LAND".into(),
    ))
}
