//! Defaults of the file's keys, one function per key, named after it (serde's
//! `default = "defaults::KEY"` and the sections' `Default`s call them).

use std::path::PathBuf;

pub fn vehicle_radius_m() -> f32 {
    hestia_core::route::DEFAULT_VEHICLE_RADIUS_M
}

pub fn clearance_margin_m() -> f32 {
    hestia_core::route::DEFAULT_CLEARANCE_MARGIN_M
}

use crate::planners::PlannerName;

pub fn state_directory() -> PathBuf {
    PathBuf::from("/var/lib/hestia")
}
pub fn max_upload_mb() -> u64 {
    64
}
pub fn max_upload_total_mb() -> u64 {
    256
}
pub fn max_ftp_sessions() -> usize {
    4
}
pub fn check_memory_mb() -> u64 {
    2048
}
pub fn check_timeout_s() -> f64 {
    60.0
}
pub fn max_mb() -> u64 {
    2048
}
pub fn min_free_mb() -> u64 {
    256
}
pub fn cloud_voxel_m() -> f32 {
    0.01
}

pub fn system_id() -> u8 {
    1
}
pub fn component_id() -> u8 {
    191
}
pub fn target_component() -> u8 {
    1
}
pub fn setpoint_rate_hz() -> f64 {
    20.0
}
pub fn request_streams() -> bool {
    true
}
pub fn scene_min() -> [f32; 3] {
    [-10.0, -10.0, 0.0]
}
pub fn scene_max() -> [f32; 3] {
    [10.0, 10.0, 20.0]
}
pub fn floor_margin_m() -> f32 {
    1.0
}
pub fn max_step_m() -> f32 {
    3.0
}
pub fn takeoff_height_m() -> f32 {
    5.0
}
pub fn views() -> usize {
    30
}
pub fn target_coverage() -> f32 {
    1.0
}
pub fn fusion_stride() -> u32 {
    1
}
pub fn name() -> PlannerName {
    PlannerName::Frontier
}
pub fn time_budget_s() -> f64 {
    0.5
}
pub fn retry_s() -> f64 {
    1.0
}
pub fn max_failures() -> u32 {
    3
}
pub fn heartbeat_s() -> f64 {
    3.0
}
pub fn position_s() -> f64 {
    1.0
}
pub fn stale_abort_s() -> f64 {
    30.0
}
pub fn command_ack_s() -> f64 {
    1.0
}
pub fn command_retries() -> u32 {
    3
}
pub fn connect_s() -> f64 {
    30.0
}
pub fn takeoff_s() -> f64 {
    60.0
}
pub fn fly_s() -> f64 {
    60.0
}
pub fn capture_s() -> f64 {
    5.0
}
pub fn capture_retries() -> u32 {
    3
}
pub fn landing_s() -> f64 {
    120.0
}
pub fn position_m() -> f32 {
    0.3
}
pub fn yaw_deg() -> f32 {
    3.0
}
pub fn gimbal_pitch_deg() -> f32 {
    3.0
}
pub fn speed_m_s() -> f32 {
    0.5
}
