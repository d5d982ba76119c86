//! Ground-station commands addressed to the companion (routed through the autopilot):
//! `MAV_CMD_USER_1` starts a harvest, `MAV_CMD_USER_2` aborts. Every command is answered
//! (COMMAND_ACK), never silence: from a system outside `link.gcs_system_ids`, or unsigned
//! while signing is required, with `DENIED`; a start that cannot run now with
//! `TEMPORARILY_REJECTED` or `DENIED` and a STATUSTEXT saying why.
//!
//! A start goes to the harvest engine through a bounded queue; the engine's first answer is
//! awaited here for at most [`ENGINE_ANSWER_S`], the ground station seeing `IN_PROGRESS`
//! meanwhile. Later progress and the final result come from the engine through requests; a
//! final result sent while the link is lost is sent again when it is back, after the texts
//! the ground station missed.

use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavResult};
use mavlink::MavHeader;
use tokio::sync::{mpsc, oneshot};

use super::Core;
use crate::link::safety::StopReason;
use crate::time::Timestamp;

/// How long the engine may take to answer a start (s).
const ENGINE_ANSWER_S: f64 = 2.0;

/// An operator command for the harvest engine, with the way to answer it.
#[derive(Debug)]
pub struct OperatorRequest {
    /// Mission index (0 = harvest here).
    pub mission: u32,
    /// Most fruits to pick (0 = no limit).
    pub max_fruits: u32,
    /// The answer: ACCEPTED / IN_PROGRESS to start, DENIED / TEMPORARILY_REJECTED with a reason.
    pub reply: oneshot::Sender<(MavResult, String)>,
}

/// The running operator command, for progress ACKs.
#[derive(Debug)]
struct Running {
    sysid: u8,
    compid: u8,
    /// The engine's first answer, until it comes or the deadline passes.
    answer: Option<(oneshot::Receiver<(MavResult, String)>, Timestamp)>,
}

/// Operator-command state.
#[derive(Debug)]
pub(super) struct GcsState {
    operator: Option<mpsc::Sender<OperatorRequest>>,
    running: Option<Running>,
    /// A start's final answer sent while the link was lost: (system, component, result),
    /// sent again when the link is back.
    final_unheard: Option<(u8, u8, MavResult)>,
}

impl GcsState {
    pub(super) fn new(operator: Option<mpsc::Sender<OperatorRequest>>) -> Self {
        Self {
            operator,
            running: None,
            final_unheard: None,
        }
    }
}

impl Core {
    pub(super) fn signing_required(&self) -> bool {
        self.cfg
            .signing
            .as_ref()
            .is_some_and(|s| s.require_signed_commands)
    }

    fn ack_gcs(&mut self, sys: u8, comp: u8, command: MavCmd, result: MavResult, progress: u8) {
        self.send(&mavlink::dialects::ardupilotmega::MavMessage::COMMAND_ACK(
            apm::COMMAND_ACK_DATA {
                command,
                result,
                progress,
                result_param2: 0,
                target_system: sys,
                target_component: comp,
            },
        ));
    }

    pub(super) fn on_gcs_command(
        &mut self,
        h: &MavHeader,
        c: &apm::COMMAND_LONG_DATA,
        signed: bool,
        now: Timestamp,
    ) {
        if !self.addressed_to_us(c.target_system, c.target_component) || c.target_component == 0 {
            return;
        }
        let (sys, comp) = (h.system_id as u8, h.component_id);
        if self.signing_required() && !signed {
            self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_DENIED, 0);
            self.status_text(
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                "AvoHarvest: unsigned command refused (signing required)",
            );
            return;
        }
        if !self.cfg.gcs_system_ids.contains(&sys) {
            tracing::warn!(
                "command {:?} from system {sys}, which is not a configured ground station",
                c.command
            );
            self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_DENIED, 0);
            return;
        }
        match c.command {
            MavCmd::MAV_CMD_USER_1 => self.on_start(sys, comp, c, now),
            MavCmd::MAV_CMD_USER_2 => {
                self.stop(StopReason::Abort, now);
                if let Some(o) = self.gcs.running.take() {
                    let cancelled = MavResult::MAV_RESULT_CANCELLED;
                    self.ack_gcs(o.sysid, o.compid, MavCmd::MAV_CMD_USER_1, cancelled, 0);
                }
                self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_ACCEPTED, 0);
                self.status_text(
                    apm::MavSeverity::MAV_SEVERITY_WARNING,
                    "AvoHarvest: abort, arms stowing, holding position",
                );
            }
            other => self.ack_gcs(sys, comp, other, MavResult::MAV_RESULT_UNSUPPORTED, 0),
        }
    }

    fn refuse_start(&mut self, sys: u8, comp: u8, result: MavResult, why: &str) {
        self.ack_gcs(sys, comp, MavCmd::MAV_CMD_USER_1, result, 0);
        self.status_text(apm::MavSeverity::MAV_SEVERITY_ERROR, why);
    }

    fn on_start(&mut self, sys: u8, comp: u8, c: &apm::COMMAND_LONG_DATA, now: Timestamp) {
        if self.gcs.running.is_some() {
            // A retry of the running start, or a second start: report the one in progress.
            let result = if c.confirmation > 0 {
                MavResult::MAV_RESULT_IN_PROGRESS
            } else {
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            };
            self.ack_gcs(sys, comp, c.command, result, 0);
            return;
        }
        let valid = |v: f32| v.is_finite() && v >= 0.0 && v.fract() == 0.0;
        if !valid(c.param1) || !valid(c.param2) {
            let why = "AvoHarvest: start needs param1 = mission index >= 0 and param2 = max fruits >= 0 (whole numbers)";
            return self.refuse_start(sys, comp, MavResult::MAV_RESULT_DENIED, why);
        }
        let Some(op) = self.gcs.operator.clone() else {
            let why = "AvoHarvest: cannot harvest: no camera and no arm servos are attached to this companion";
            return self.refuse_start(sys, comp, MavResult::MAV_RESULT_DENIED, why);
        };
        if self.safety.battery_low {
            let why = format!(
                "AvoHarvest: cannot harvest: battery {}% is at or below AVO_LOW_BATT",
                self.status.battery_percent
            );
            return self.refuse_start(sys, comp, MavResult::MAV_RESULT_DENIED, &why);
        }
        let (tx, rx) = oneshot::channel();
        let req = OperatorRequest {
            mission: c.param1 as u32,
            max_fruits: c.param2 as u32,
            reply: tx,
        };
        // No autopilot, or the engine is busy with a previous start: try again later.
        if !self.status.link_up || op.try_send(req).is_err() {
            let result = MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
            self.ack_gcs(sys, comp, c.command, result, 0);
            return;
        }
        self.gcs.running = Some(Running {
            sysid: sys,
            compid: comp,
            answer: Some((rx, now.offset_secs(ENGINE_ANSWER_S))),
        });
        self.ack_gcs(sys, comp, c.command, MavResult::MAV_RESULT_IN_PROGRESS, 0);
    }

    /// Collects the engine's first answer to a start, or gives up at the deadline.
    pub(super) fn poll_operator(&mut self, now: Timestamp) {
        let Some(run) = &mut self.gcs.running else {
            return;
        };
        let Some((rx, deadline)) = &mut run.answer else {
            return;
        };
        let answer = match rx.try_recv() {
            Ok(a) => a,
            Err(oneshot::error::TryRecvError::Empty) if now < *deadline => return,
            Err(_) => (
                MavResult::MAV_RESULT_FAILED,
                "AvoHarvest: the harvest engine did not answer".to_string(),
            ),
        };
        run.answer = None;
        let (result, text) = answer;
        if !text.is_empty() {
            self.status_text(apm::MavSeverity::MAV_SEVERITY_INFO, &text);
        }
        if result != MavResult::MAV_RESULT_IN_PROGRESS {
            self.operator_done(result);
        }
    }

    pub(super) fn operator_progress(&mut self, pct: u8) {
        if let Some(o) = &self.gcs.running {
            let (s, c) = (o.sysid, o.compid);
            let r = MavResult::MAV_RESULT_IN_PROGRESS;
            self.ack_gcs(s, c, MavCmd::MAV_CMD_USER_1, r, pct.min(100));
        }
    }

    pub(super) fn operator_done(&mut self, result: MavResult) {
        if let Some(o) = self.gcs.running.take() {
            self.ack_gcs(o.sysid, o.compid, MavCmd::MAV_CMD_USER_1, result, 100);
            // The only final answer a long-running command gets: kept until it can be heard.
            if !self.status.link_up {
                self.gcs.final_unheard = Some((o.sysid, o.compid, result));
            }
        }
    }

    /// A final answer is waiting for the link to come back.
    pub(super) fn gcs_final_unheard(&self) -> bool {
        self.gcs.final_unheard.is_some()
    }

    /// Sends the final answer the ground station could not hear, once.
    pub(super) fn resend_final(&mut self) {
        if let Some((sys, comp, result)) = self.gcs.final_unheard.take() {
            self.ack_gcs(sys, comp, MavCmd::MAV_CMD_USER_1, result, 100);
        }
    }
}
