//! Inputs: MAVLink messages, heartbeats, camera frames and shutdown, turned into state.

use super::*;

impl<C: Clock> Mission<C> {
    pub(super) fn on_mavlink(&mut self, r: &Received, now: Duration, out: &mut Vec<Output>) {
        let sys = r.header.system_id as u8;
        let comp = r.header.component_id;
        if let MavMessage::HEARTBEAT(hb) = &r.message {
            self.on_heartbeat(hb, sys, comp, now);
            return;
        }
        let Some(fc) = self.fc else { return };
        if sys != fc.system {
            return;
        }
        match &r.message {
            MavMessage::LOCAL_POSITION_NED(p) => {
                let fc_us = u64::from(p.time_boot_ms) * 1000;
                if let Some(last) = self.position
                    && fc_us + 1_000_000 < last.fc_us
                {
                    log::warn!(
                        "flight controller clock went back: it rebooted; pose history cleared"
                    );
                    self.positions.clear();
                    self.yaws.clear();
                    self.pitches.clear();
                }
                let ned = Vec3::new(p.x, p.y, p.z);
                let vel = Vec3::new(p.vx, p.vy, p.vz);
                if !(ned.iter().all(|v| v.is_finite())) {
                    return;
                }
                let enu = self.frame.ned_to_enu(&ned);
                let velocity = LocalFrame::ned_vector_to_enu(&vel);
                self.positions.push(fc_us, enu);
                self.position = Some(Position {
                    received: now,
                    enu,
                    velocity,
                    fc_us,
                });
            }
            MavMessage::ATTITUDE(a) if a.yaw.is_finite() => {
                let yaw = frames::yaw_ned_to_enu(a.yaw);
                self.yaws.push(u64::from(a.time_boot_ms) * 1000, Angle(yaw));
                self.yaw = Some(yaw);
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
                if let Some(p) = frames::quaternion_pitch(g.q) {
                    let pitch = frames::gimbal_pitch_to_camera(p);
                    self.pitches
                        .push(u64::from(g.time_boot_ms) * 1000, Angle(pitch));
                    self.gimbal = Some((now, pitch));
                }
            }
            MavMessage::COMMAND_ACK(ack) => {
                if let Some(outcome) = self.commander.on_ack(ack, now) {
                    self.on_command_done(outcome, now, out);
                }
            }
            MavMessage::STATUSTEXT(t) => {
                let text = t.text.to_str().unwrap_or("<non-UTF-8 text>");
                match t.severity {
                    MavSeverity::MAV_SEVERITY_EMERGENCY
                    | MavSeverity::MAV_SEVERITY_ALERT
                    | MavSeverity::MAV_SEVERITY_CRITICAL
                    | MavSeverity::MAV_SEVERITY_ERROR => log::error!("flight controller: {text}"),
                    MavSeverity::MAV_SEVERITY_WARNING => log::warn!("flight controller: {text}"),
                    _ => log::info!("flight controller: {text}"),
                }
            }
            MavMessage::EXTENDED_SYS_STATE(s) => self.landed_state = Some(s.landed_state),
            _ => {}
        }
    }

    pub(super) fn on_heartbeat(&mut self, hb: &HEARTBEAT_DATA, sys: u8, comp: u8, now: Duration) {
        let autopilot = match hb.autopilot {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Autopilot::Ardupilot,
            MavAutopilot::MAV_AUTOPILOT_PX4 => Autopilot::Px4,
            // Ground stations, gimbals, other companions: not a flight controller.
            _ => return,
        };
        let m = &self.cfg.mavlink;
        if (m.target_system != 0 && sys != m.target_system)
            || (m.target_component != 0 && comp != m.target_component)
        {
            return;
        }
        match &mut self.fc {
            None => {
                log::info!(
                    "flight controller found: {autopilot:?}, system {sys}, component {comp}"
                );
                self.commander.set_target(sys, comp);
                self.report.autopilot = Some(autopilot);
                self.fc = Some(FlightController {
                    autopilot,
                    system: sys,
                    component: comp,
                    custom_mode: hb.custom_mode,
                    armed: hb
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    last_heartbeat: now,
                });
            }
            Some(fc) if fc.system == sys && fc.component == comp => {
                fc.custom_mode = hb.custom_mode;
                fc.armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                fc.last_heartbeat = now;
                if !self.mode_confirmed
                    && self.mode_accepted
                    && hb.custom_mode == self.control_mode()
                {
                    self.mode_confirmed = true;
                }
            }
            Some(_) => {}
        }
    }

    pub(super) fn on_frame(&mut self, f: Frame, now: Duration, out: &mut Vec<Output>) {
        let Phase::Capture { seq, attempts, .. } = self.phase else {
            self.report.stale_frames += 1;
            return;
        };
        if f.seq != seq {
            self.report.stale_frames += 1;
            return;
        }
        let Some(pose) = self.pose_at(f.timestamp_us) else {
            self.report.unposed_frames += 1;
            log::warn!(
                "frame {seq} at t={} us is outside the pose history: captured again",
                f.timestamp_us
            );
            self.retry_capture(now, attempts, out);
            return;
        };
        let k = self.cfg.intrinsics();
        let image = DepthImage {
            width: f.width,
            height: f.height,
            data: &f.depth,
        };
        match self
            .grid
            .fuse_depth(&k, &pose, &image, self.cfg.mission.fusion_stride)
        {
            Ok(stats) => {
                self.report.views_taken += 1;
                self.last_pose = Some(pose);
                self.image = f.gray.iter().map(|&g| f32::from(g) / 255.0).collect();
                self.image_size = (f.width as usize, f.height as usize);
                if self.image.len() != self.image_size.0 * self.image_size.1 {
                    self.image.clear();
                }
                log::info!(
                    "view {}/{} fused at ({:.2}, {:.2}, {:.2}) yaw {:.1} pitch {:.1}: {} hits, {} new faces, coverage estimate {:.3}",
                    self.report.views_taken,
                    self.cfg.mission.views,
                    pose.position.x,
                    pose.position.y,
                    pose.position.z,
                    pose.yaw.to_degrees(),
                    pose.pitch.to_degrees(),
                    stats.hits,
                    stats.faces_newly_seen,
                    self.coverage_estimate()
                );
                self.after_capture(now);
            }
            Err(e) => {
                self.report.refused_frames += 1;
                log::warn!("frame {seq} refused by fusion: {e}");
                self.retry_capture(now, attempts, out);
            }
        }
    }

    pub(super) fn on_shutdown(&mut self, now: Duration) {
        if matches!(self.phase, Phase::Stopping { .. } | Phase::Done) {
            return;
        }
        log::warn!(
            "shutdown requested: finishing the command in flight, then leaving the vehicle holding"
        );
        if !self.airborne {
            self.commander.abandon();
            self.end(false, "interrupted by signal before takeoff".into());
            return;
        }
        // Returning or landing: the flight controller carries on by itself. Otherwise the
        // vehicle is ours to leave holding.
        self.stop_hold = !matches!(self.phase, Phase::Finishing { .. } | Phase::Landing { .. });
        if self.stop_hold {
            self.hold_here();
        }
        let _ = now;
        self.phase = Phase::Stopping { stage: 0 };
    }
}
