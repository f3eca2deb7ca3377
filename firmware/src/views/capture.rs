//! Capturing: requesting a frame, taking it in (posed, fused) or asking again.

use super::*;
use crate::camera_source::{CameraError, DepthFrame, StampClock};
use crate::recorder::Record;
use crate::scan::Fused;

impl ViewCycle {
    pub(super) fn request_capture<C: Clock>(
        &mut self,
        attempts: u32,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1).max(1);
        let fc_time_us = at.tel.position.map_or(0, |p| p.fc_us);
        self.state = ViewState::Capture {
            seq,
            sent_at: at.now,
            attempts: attempts + 1,
        };
        out.push(ViewStep::Capture { seq, fc_time_us });
    }

    pub(super) fn retry_capture<C: Clock>(
        &mut self,
        attempts: u32,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        if attempts > at.cfg.timeouts.capture_retries {
            self.end(
                false,
                format!("camera: no usable depth frame after {attempts} requests"),
                at,
                out,
            );
        } else {
            self.request_capture(attempts, at, out);
        }
    }

    /// A camera fault, counted; while the cycle is `active` and the frame we wait for
    /// arrived corrupt: ask again now, not at the timeout.
    pub fn on_camera_fault<C: Clock>(
        &mut self,
        e: &CameraError,
        active: bool,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        self.counts.malformed_camera += 1;
        log::warn!("camera: {e}");
        if let (
            Some(seq),
            ViewState::Capture {
                seq: want,
                attempts,
                ..
            },
        ) = (e.corrupt_frame_seq(), self.state)
            && active
            && seq == want
        {
            self.retry_capture(attempts, at, out);
        }
    }

    /// A frame arrived after the cycle stopped flying: counted, not fused.
    pub fn on_late_frame(&mut self) {
        self.counts.stale_frames += 1;
    }

    /// A depth frame: fused when it answers the request we wait for and can be posed.
    pub fn on_frame<C: Clock>(&mut self, f: DepthFrame, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let ViewState::Capture { seq, attempts, .. } = self.state else {
            self.counts.stale_frames += 1;
            return;
        };
        if f.seq != seq {
            self.counts.stale_frames += 1;
            return;
        }
        self.pose_and_fuse(f, at.now, attempts, at, out);
    }

    /// Fuses `f` at the pose interpolated at its timestamp; a frame newer than the
    /// telemetry waits for it (since `since`, up to the position timeout).
    fn pose_and_fuse<C: Clock>(
        &mut self,
        f: DepthFrame,
        since: Duration,
        attempts: u32,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) {
        let seq = f.seq;
        let fixed_pitch = at.cfg.camera.fixed_pitch;
        if at.tel.gimbal.is_none() && fixed_pitch.is_none() {
            // Nobody measured the camera's pitch: fusing at the commanded one would
            // corrupt the grid (a level camera fused as if pitched). Refused, and said.
            self.counts.refused_frames += 1;
            return self.end(
                false,
                "no gimbal attitude (GIMBAL_DEVICE_ATTITUDE_STATUS) and no camera.fixed_pitch_deg: frames are not fused at a pitch nobody measured".into(),
                at,
                out,
            );
        }
        let mut f = f;
        if f.clock != StampClock::Vehicle {
            // A camera bridge's stamp: into the flight controller's clock, by TIMESYNC.
            let origin = at.clock.monotonic_origin();
            let Some(fc_us) = at.tel.frame_time_us(f.timestamp_us, f.clock, origin) else {
                let waited = at.now.saturating_sub(since).as_secs_f64();
                if waited <= at.cfg.timeouts.position_s {
                    self.awaiting_pose = Some((f, since));
                    return;
                }
                self.counts.unposed_frames += 1;
                log::warn!(
                    "frame {seq} is stamped in the companion's monotonic clock and TIMESYNC has no estimate of the flight controller's clock: captured again"
                );
                self.retry_capture(attempts, at, out);
                return;
            };
            if let Some(e) = at.tel.timesync.estimate() {
                log::info!(
                    "frame {seq}: companion monotonic {} us is flight controller {fc_us} us (TIMESYNC offset {:.6} s, drift {:.1} ppm, best round trip {:.2} ms)",
                    f.timestamp_us,
                    e.offset_ns * 1e-9,
                    e.drift * 1e6,
                    e.best_rtt_ns as f64 * 1e-6
                );
            }
            f.timestamp_us = fc_us;
            f.clock = StampClock::Vehicle;
        }
        let Some(pose) = at.tel.pose_at(f.timestamp_us, &at.cfg.camera) else {
            let waited = at.now.saturating_sub(since).as_secs_f64();
            if at.tel.behind(f.timestamp_us) && waited <= at.cfg.timeouts.position_s {
                self.awaiting_pose = Some((f, since));
                return;
            }
            self.counts.unposed_frames += 1;
            log::warn!(
                "frame {seq} at t={} us is outside the pose history: captured again",
                f.timestamp_us
            );
            self.retry_capture(attempts, at, out);
            return;
        };
        match self.scan.begin_fuse(at.cfg, pose, f) {
            // Fused a slice at a time from the loop's next tick (`Mission::step`).
            Ok(()) => self.state = ViewState::Fuse { seq },
            Err(e) => {
                self.counts.refused_frames += 1;
                log::warn!("frame {seq} refused by fusion: {e}");
                self.retry_capture(attempts, at, out);
            }
        }
    }

    /// A frame that waits for telemetry to reach its timestamp: posed and fused once it
    /// has, or dropped (and asked for again) at the position timeout.
    pub(super) fn pose_waiting<C: Clock>(
        &mut self,
        attempts: u32,
        at: &Now<'_, C>,
        out: &mut Vec<ViewStep>,
    ) -> bool {
        let Some((f, since)) = self.awaiting_pose.take() else {
            return false;
        };
        self.pose_and_fuse(f, since, attempts, at, out);
        true
    }

    /// Fuses another slice of the frame; once it is all in, records it and moves on.
    pub(super) fn fuse_more<C: Clock>(&mut self, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let Some(Fused {
            pose: posed,
            frame,
            stats,
        }) = self.scan.fuse_for(at.cfg, at.clock, FUSION_SLICE)
        else {
            return;
        };
        let pose = posed.view;
        log::info!(
            "view {}/{} fused at ({:.2}, {:.2}, {:.2}) yaw {:.1} pitch {:.1}: {} hits, {} new faces, coverage estimate {:.3}",
            self.scan.views(),
            at.cfg.mission.views,
            pose.position.x,
            pose.position.y,
            pose.position.z,
            pose.yaw.to_degrees(),
            pose.pitch.to_degrees(),
            stats.hits,
            stats.faces_newly_seen,
            self.coverage_estimate()
        );
        out.push(ViewStep::Record(Record::Capture {
            view: self.scan.views(),
            pose: posed,
            frame,
            grid: Box::new(self.scan.grid().clone()),
        }));
        self.after_capture(at, out);
    }

    fn after_capture<C: Clock>(&mut self, at: &Now<'_, C>, out: &mut Vec<ViewStep>) {
        let views = self.scan.views();
        let target = at.cfg.mission.target_coverage;
        if views >= at.cfg.mission.views {
            self.end(
                true,
                format!("view budget reached ({views} views)"),
                at,
                out,
            );
        } else if target < 1.0 && self.coverage_estimate() >= target {
            self.end(
                true,
                format!(
                    "coverage estimate {:.3} reached the target",
                    self.coverage_estimate()
                ),
                at,
                out,
            );
        } else {
            self.next_view(at, out);
        }
    }
}
