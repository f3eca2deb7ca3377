//! The SITL camera's side of the vehicle loop: capture requests answered with frames
//! rendered at the true pose (or with the configured fault), each one scored.

use hestia_core::mount::BodyAttitude;

use hestia_wire::StampClock;

use super::{Vehicle, emit};
use crate::profile::frame_seed;
use crate::vehicle::args::CameraClock;
use crate::vehicle::camera_server;
use crate::vehicle::events::VehicleEvent;
use crate::vehicle::faults::{self, CameraFault};

impl Vehicle<'_> {
    /// Answers every capture request; starts the dropout when its view is reached.
    pub(super) fn serve_camera(&mut self) {
        let fault = self.camera_fault();
        self.w.cam.refuse = fault == Some(CameraFault::Blackout);
        for req in self.w.cam.poll() {
            match fault {
                Some(CameraFault::Stall) => continue,
                Some(CameraFault::Junk) => {
                    let junk = faults::junk(faults::JUNK_BYTES, u64::from(req.seq));
                    if self.w.cam.send_raw(&junk).is_ok() {
                        self.w.cam.stats.junk_sent += 1;
                    }
                    continue;
                }
                _ => {}
            }
            if !self.capture(req.seq) {
                continue;
            }
            let reached = self
                .a
                .telemetry_dropout_at_view
                .is_some_and(|v| self.w.scorer.views >= v);
            if reached
                && let Some((start, end)) =
                    self.dropout
                        .start(self.t, self.a.telemetry_dropout_s, &self.w.ap)
            {
                emit(&VehicleEvent::Dropout { start, end });
            }
            if !self.rebooted
                && self
                    .a
                    .reboot_at_view
                    .is_some_and(|v| self.w.scorer.views >= v)
            {
                self.rebooted = true;
                self.booted = self.t;
                emit(&VehicleEvent::Status {
                    t: self.t,
                    text: "flight controller rebooted: its clock restarts".into(),
                });
            }
        }
    }

    /// Renders at the true pose (the body's, on its mount) and sends the frame (corrupted
    /// every `--corrupt-every`); scores it unless corrupted. Whether it was scored.
    fn capture(&mut self, seq: u32) -> bool {
        let (pos, yaw, pitch) = self.w.ap.camera_pose_enu();
        let (roll_body, pitch_body) = self.w.ap.body.tilt();
        let body = BodyAttitude {
            roll: roll_body,
            pitch: pitch_body,
            yaw_enu: yaw,
        };
        let Some(posed) = self.w.mount.pose(pos, &body, pitch) else {
            emit(&VehicleEvent::Error {
                what: "render: the camera's pose is not finite".into(),
            });
            return false;
        };
        let pose = posed.view;
        if let Err(e) =
            self.w
                .renderer
                .render_frame_par_into(&self.w.k, &posed.frame, &mut self.frame)
        {
            emit(&VehicleEvent::Error {
                what: format!("render: {e}"),
            });
            return false;
        }
        let fc_us = (self.fc_clock_at(self.t).max(0.0) * 1e6) as u64;
        let (ts, clock) = match self.a.camera_clock {
            CameraClock::Vehicle => (fc_us, StampClock::Vehicle),
            CameraClock::Monotonic => (self.monotonic_us_at(self.t), StampClock::Monotonic),
        };
        // What the camera sends carries its errors; the score is of what was there.
        let sent = if self.a.camera_profile.noise().is_some() {
            self.measured.clone_from(&self.frame);
            self.a
                .camera_profile
                .degrade(&mut self.measured.depth, frame_seed(&pose));
            &self.measured
        } else {
            &self.frame
        };
        let Ok(mut bytes) = camera_server::encode(sent, seq, ts, clock) else {
            return false;
        };
        let cam = &mut self.w.cam;
        let n = cam.stats.frames_sent + 1;
        let corrupted = self.a.corrupt_every > 0 && n.is_multiple_of(self.a.corrupt_every);
        if corrupted {
            camera_server::corrupt(&mut bytes);
            cam.stats.frames_corrupted += 1;
        }
        if cam.send(&bytes).is_err() || corrupted {
            return false;
        }
        if let Err(e) = self.w.scorer.add(&posed.frame, &self.frame) {
            emit(&VehicleEvent::Error {
                what: format!("fusion: {e}"),
            });
            return false;
        }
        let c = self.w.scorer.coverage();
        emit(&VehicleEvent::Capture {
            view: self.w.scorer.views,
            seq,
            t: self.t,
            fc_us,
            pose: [
                pose.position.x,
                pose.position.y,
                pose.position.z,
                pose.yaw,
                pose.pitch,
            ]
            .map(f64::from),
            face_coverage: f64::from(c.face_ratio()),
            voxel_coverage: f64::from(c.voxel_ratio()),
        });
        true
    }

    /// The camera fault in force now, if any (it begins once its view was captured; a
    /// blackout ends after its time).
    fn camera_fault(&mut self) -> Option<CameraFault> {
        let fault = self.a.camera_fault?;
        if self.camera_fault_since.is_none() && self.w.scorer.views >= self.a.camera_fault_at_view {
            self.camera_fault_since = Some(self.t);
            emit(&VehicleEvent::Status {
                t: self.t,
                text: format!("camera fault: {fault:?}"),
            });
        }
        let since = self.camera_fault_since?;
        match fault {
            CameraFault::Blackout if self.t > since + self.a.camera_fault_s => None,
            f => Some(f),
        }
    }
}
