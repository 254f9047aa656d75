//! [`Gcs`]: a minimal ground station for tests against a real autopilot: one MAVLink 2
//! connection (the `hil` transports: `tcpout:` to a SITL's serial port, `udpin:` …), every
//! frame heard kept with its arrival time, and the requests a test needs (message
//! intervals, parameters, commands), each waiting for its answer.

use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

use mavlink::{MavHeader, Message};
use whiskerd::dialect::{self as d, MavMessage};

use super::SitlError;
use crate::autopilot::transport::{Incoming, Transport};
use crate::autopilot::Endpoint;

/// One frame heard.
#[derive(Debug, Clone)]
pub struct Heard {
    /// Seconds since the connection was opened (wall clock).
    pub t: f64,
    /// Header.
    pub header: MavHeader,
    /// Message.
    pub message: MavMessage,
}

/// The ground station.
pub struct Gcs {
    transport: Transport,
    rx: Receiver<Incoming>,
    header: MavHeader,
    opened: Instant,
    target: (u8, u8),
    /// Everything heard so far, in arrival order.
    pub log: Vec<Heard>,
}

impl std::fmt::Debug for Gcs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gcs")
            .field("target", &self.target)
            .field("heard", &self.log.len())
            .finish()
    }
}

/// A fixed-size MAVLink string from `s`.
fn name16(s: &str) -> mavlink::types::CharArray<16> {
    s.into()
}

impl Gcs {
    /// Opens `endpoint` as system 255, component 190 (MAV_COMP_ID_MISSIONPLANNER) and
    /// waits for the autopilot's HEARTBEAT.
    pub fn connect(endpoint: &str, timeout: Duration) -> Result<Self, SitlError> {
        let ep: Endpoint =
            endpoint
                .parse()
                .map_err(|e: crate::autopilot::transport::EndpointError| {
                    SitlError::Refused(e.to_string())
                })?;
        let (tx, rx) = channel();
        let transport = Transport::open(&ep, tx).map_err(|source| SitlError::Io {
            what: format!("open {endpoint}"),
            source,
        })?;
        let mut g = Gcs {
            transport,
            rx,
            header: MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 0,
            },
            opened: Instant::now(),
            target: (1, 1),
            log: Vec::new(),
        };
        let hb = g.wait_for(timeout, "the autopilot's HEARTBEAT", |h| match &h.message {
            MavMessage::HEARTBEAT(b)
                if b.autopilot != d::MavAutopilot::MAV_AUTOPILOT_INVALID
                    && b.mavtype != d::MavType::MAV_TYPE_GCS
                    && b.mavtype != d::MavType::MAV_TYPE_ONBOARD_CONTROLLER =>
            {
                Some((h.header.system_id as u8, h.header.component_id))
            }
            _ => None,
        })?;
        g.target = hb;
        Ok(g)
    }

    /// The autopilot (system, component).
    pub fn target(&self) -> (u8, u8) {
        self.target
    }

    /// When the connection was opened (time zero of [`Heard::t`]).
    pub fn opened(&self) -> Instant {
        self.opened
    }

    /// Seconds since the connection was opened.
    pub fn now(&self) -> f64 {
        self.opened.elapsed().as_secs_f64()
    }

    fn take(&mut self, inc: Incoming) -> &Heard {
        self.log.push(Heard {
            t: inc.at.saturating_duration_since(self.opened).as_secs_f64(),
            header: inc.header,
            message: inc.message,
        });
        self.log.last().expect("just pushed")
    }

    /// Receives for `d`.
    pub fn pump(&mut self, d: Duration) {
        let end = Instant::now() + d;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match self.rx.recv_timeout(left) {
                Ok(inc) => {
                    self.take(inc);
                }
                Err(_) => break,
            }
        }
    }

    /// Receives until `f` returns a value for a newly heard frame, or `timeout`.
    pub fn wait_for<T>(
        &mut self,
        timeout: Duration,
        what: &str,
        mut f: impl FnMut(&Heard) -> Option<T>,
    ) -> Result<T, SitlError> {
        let start = Instant::now();
        let end = start + timeout;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(SitlError::Timeout(
                    start.elapsed().as_secs_f64(),
                    what.to_string(),
                ));
            }
            if let Ok(inc) = self.rx.recv_timeout(left) {
                if let Some(v) = f(self.take(inc)) {
                    return Ok(v);
                }
            }
        }
    }

    /// Sends a message.
    pub fn send(&mut self, msg: &MavMessage) {
        self.transport.send(self.header, msg);
        self.header.sequence = self.header.sequence.wrapping_add(1);
    }

    /// COMMAND_LONG to the autopilot, waiting for its COMMAND_ACK (re-sent once a second);
    /// an error unless MAV_RESULT_ACCEPTED.
    pub fn command(&mut self, command: d::MavCmd, p: [f32; 7]) -> Result<(), SitlError> {
        for confirmation in 0..5u8 {
            self.send(&MavMessage::COMMAND_LONG(d::COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command,
                target_system: self.target.0,
                target_component: self.target.1,
                confirmation,
            }));
            let ack = self.wait_for(Duration::from_secs(1), "COMMAND_ACK", |h| {
                match &h.message {
                    MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                    _ => None,
                }
            });
            match ack {
                Ok(d::MavResult::MAV_RESULT_ACCEPTED) => return Ok(()),
                Ok(r) => return Err(SitlError::Refused(format!("{command:?}: {r:?}"))),
                Err(_) => continue,
            }
        }
        Err(SitlError::Timeout(
            5.0,
            format!("COMMAND_ACK of {command:?}"),
        ))
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for message `id` at `hz`.
    pub fn set_interval(&mut self, id: u32, hz: f64) -> Result<(), SitlError> {
        self.command(
            d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [id as f32, (1e6 / hz) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }

    fn param_value(h: &Heard, name: &str) -> Option<f32> {
        match &h.message {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str().is_ok_and(|s| s == name) => {
                Some(p.param_value)
            }
            _ => None,
        }
    }

    /// Reads parameter `name` (PARAM_REQUEST_READ, re-sent once a second).
    pub fn read_param(&mut self, name: &str) -> Result<f32, SitlError> {
        for _ in 0..5 {
            self.send(&MavMessage::PARAM_REQUEST_READ(
                d::PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: self.target.0,
                    target_component: self.target.1,
                    param_id: name16(name),
                },
            ));
            if let Ok(v) =
                self.wait_for(Duration::from_secs(1), name, |h| Self::param_value(h, name))
            {
                return Ok(v);
            }
        }
        Err(SitlError::Timeout(5.0, format!("PARAM_VALUE {name}")))
    }

    /// Sets parameter `name` (a float) and waits for the echo.
    pub fn set_param(&mut self, name: &str, value: f32) -> Result<f32, SitlError> {
        for _ in 0..5 {
            self.send(&MavMessage::PARAM_SET(d::PARAM_SET_DATA {
                param_value: value,
                target_system: self.target.0,
                target_component: self.target.1,
                param_id: name16(name),
                param_type: d::MavParamType::MAV_PARAM_TYPE_REAL32,
            }));
            if let Ok(v) =
                self.wait_for(Duration::from_secs(1), name, |h| Self::param_value(h, name))
            {
                return Ok(v);
            }
        }
        Err(SitlError::Timeout(5.0, format!("PARAM_VALUE {name}")))
    }

    /// The frames of message `id` heard between `t0` and `t1` [s].
    pub fn heard_of(&self, id: u32, t0: f64, t1: f64) -> impl Iterator<Item = &Heard> {
        self.log
            .iter()
            .filter(move |h| h.message.message_id() == id && h.t >= t0 && h.t <= t1)
    }

    /// Every STATUSTEXT heard (single-chunk texts), with its time.
    pub fn texts(&self) -> Vec<(f64, u8, String)> {
        self.log
            .iter()
            .filter_map(|h| match &h.message {
                MavMessage::STATUSTEXT(s) => Some((
                    h.t,
                    h.header.component_id,
                    s.text.to_str().unwrap_or("").to_string(),
                )),
                _ => None,
            })
            .collect()
    }
}
