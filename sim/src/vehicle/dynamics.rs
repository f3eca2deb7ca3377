//! Point-mass multirotor and gimbal dynamics, stepped by a simulated clock.
//!
//! The position controller asks for a velocity proportional to the position error, capped
//! by the speed limits and by the speed from which the acceleration limit can still stop
//! at the target (so it does not overshoot); the velocity follows at the acceleration
//! limit. Yaw turns at a bounded rate. The ground is a plane the body cannot pass.

use hestia_core::Vec3;
use hestia_core::camera::wrap_angle;

/// Standard gravity, m/s^2.
const GRAVITY: f32 = 9.806_65;

/// Motion limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Horizontal speed (m/s).
    pub speed_h: f32,
    /// Climb speed (m/s).
    pub speed_up: f32,
    /// Descent speed (m/s).
    pub speed_down: f32,
    /// Acceleration (m/s^2).
    pub accel: f32,
    /// Yaw rate (rad/s).
    pub yaw_rate: f32,
    /// Position loop gain (1/s).
    pub gain: f32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            speed_h: 5.0,
            speed_up: 2.5,
            speed_down: 1.5,
            accel: 3.0,
            yaw_rate: 1.5,
            gain: 1.2,
        }
    }
}

/// What the controller is asked to do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Motors off: the body stays on the ground, or falls if in the air.
    Off,
    /// Fly to a local NED position and yaw (NED yaw, radians).
    Position {
        /// Target.
        target: Vec3,
        /// Target yaw.
        yaw: f32,
    },
    /// Hold the horizontal position and descend at `speed` (m/s).
    Descend {
        /// North, east to hold.
        target: Vec3,
        /// Descent speed.
        speed: f32,
    },
}

/// The vehicle body in local NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Position (NED, metres).
    pub pos: Vec3,
    /// Velocity (NED, m/s).
    pub vel: Vec3,
    /// Heading (NED yaw, radians).
    pub yaw: f32,
    /// Yaw rate of the last step (rad/s).
    pub yaw_rate: f32,
    /// Down coordinate of the ground plane.
    pub ground_down: f32,
    /// Acceleration of the last step (NED, m/s^2): what the body tilts for.
    pub accel: Vec3,
}

impl Body {
    /// A body resting on the ground at `pos`.
    pub fn at_rest(pos: Vec3, yaw: f32) -> Self {
        Self {
            pos,
            vel: Vec3::zeros(),
            yaw,
            yaw_rate: 0.0,
            ground_down: pos.z,
            accel: Vec3::zeros(),
        }
    }

    /// Roll and pitch (radians, FRD body to NED: right side down, nose up positive) of a
    /// multicopter whose thrust gives the last step's acceleration against gravity: it
    /// leans into every speed change, as a real one does (level on the ground).
    pub fn tilt(&self) -> (f32, f32) {
        if self.on_ground() {
            return (0.0, 0.0);
        }
        // The body's down axis points against the thrust, a - g.
        let thrust = self.accel - Vec3::new(0.0, 0.0, GRAVITY);
        let n = thrust.norm();
        if n.is_nan() || n <= 1e-3 {
            return (0.0, 0.0);
        }
        let down = -thrust / n;
        // In the heading's frame: down = (sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)).
        let (s, c) = self.yaw.sin_cos();
        let (fwd, right) = (c * down.x + s * down.y, -s * down.x + c * down.y);
        ((-right).clamp(-1.0, 1.0).asin(), fwd.atan2(down.z))
    }

    /// Whether the body rests on the ground.
    pub fn on_ground(&self) -> bool {
        self.pos.z >= self.ground_down - 0.05 && self.vel.z.abs() < 0.2
    }

    /// Height above the ground (m).
    pub fn height(&self) -> f32 {
        self.ground_down - self.pos.z
    }

    /// Advances by `dt` seconds.
    pub fn step(&mut self, dt: f32, control: &Control, lim: &Limits) {
        let desired = match *control {
            Control::Off => {
                self.yaw_rate = 0.0;
                Vec3::new(0.0, 0.0, 3.0)
            }
            Control::Position { target, yaw } => {
                self.turn(dt, yaw, lim);
                let err = target - self.pos;
                let mut v = err * lim.gain;
                let h = (v.x * v.x + v.y * v.y).sqrt();
                let h_dist = (err.x * err.x + err.y * err.y).sqrt();
                let h_cap = lim.speed_h.min((2.0 * lim.accel * h_dist).sqrt());
                if h > h_cap && h > 0.0 {
                    v.x *= h_cap / h;
                    v.y *= h_cap / h;
                }
                let z_cap = (2.0 * lim.accel * err.z.abs()).sqrt();
                v.z =
                    v.z.clamp(-lim.speed_up.min(z_cap), lim.speed_down.min(z_cap));
                v
            }
            Control::Descend { target, speed } => {
                self.yaw_rate = 0.0;
                let err = target - self.pos;
                let mut v = err * lim.gain;
                let h = (v.x * v.x + v.y * v.y).sqrt();
                if h > lim.speed_h {
                    v *= lim.speed_h / h;
                }
                v.z = speed.min(lim.speed_down);
                v
            }
        };
        let dv = desired - self.vel;
        let max_dv = lim.accel * dt;
        let n = dv.norm();
        let before = self.vel;
        self.vel += if n > max_dv { dv * (max_dv / n) } else { dv };
        if matches!(control, Control::Off) && self.pos.z >= self.ground_down {
            self.vel = Vec3::zeros();
        }
        self.accel = if dt > 0.0 {
            (self.vel - before) / dt
        } else {
            Vec3::zeros()
        };
        self.pos += self.vel * dt;
        if self.pos.z >= self.ground_down {
            self.pos.z = self.ground_down;
            self.vel.z = self.vel.z.min(0.0);
            if self.vel.z == 0.0 {
                // Friction: a body pressed on the ground stops sliding.
                self.vel.x = 0.0;
                self.vel.y = 0.0;
            }
        }
    }

    fn turn(&mut self, dt: f32, yaw: f32, lim: &Limits) {
        let err = wrap_angle(yaw - self.yaw);
        let step = err.clamp(-lim.yaw_rate * dt, lim.yaw_rate * dt);
        self.yaw = wrap_angle(self.yaw + step);
        self.yaw_rate = step / dt;
    }
}

/// A one-axis gimbal: pitch (core convention, positive looks down) slewing at a rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gimbal {
    /// Current pitch (rad).
    pub pitch: f32,
    /// Commanded pitch (rad).
    pub target: f32,
    /// Slew rate (rad/s).
    pub rate: f32,
}

impl Gimbal {
    /// A gimbal level, slewing at `rate`.
    pub fn new(rate: f32) -> Self {
        Self {
            pitch: 0.0,
            target: 0.0,
            rate,
        }
    }

    /// Commands a pitch, clamped to the camera's range.
    pub fn command(&mut self, pitch: f32) {
        if pitch.is_finite() {
            self.target = pitch.clamp(
                hestia_core::camera::PITCH_MIN,
                hestia_core::camera::PITCH_MAX,
            );
        }
    }

    /// Advances by `dt` seconds.
    pub fn step(&mut self, dt: f32) {
        let err = self.target - self.pitch;
        self.pitch += err.clamp(-self.rate * dt, self.rate * dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_body_leans_into_its_acceleration_and_rests_level() {
        let lim = Limits::default();
        let mut b = Body::at_rest(Vec3::new(0.0, 0.0, 0.0), 0.0);
        assert_eq!(b.tilt(), (0.0, 0.0));
        b.step(
            0.1,
            &Control::Position {
                target: Vec3::new(0.0, 0.0, -5.0),
                yaw: 0.0,
            },
            &lim,
        );
        for _ in 0..50 {
            b.step(
                0.05,
                &Control::Position {
                    target: Vec3::new(0.0, 0.0, -5.0),
                    yaw: 0.0,
                },
                &lim,
            );
        }
        // Heading north, speeding up north: nose down, no roll.
        b.step(
            0.05,
            &Control::Position {
                target: Vec3::new(20.0, 0.0, -5.0),
                yaw: 0.0,
            },
            &lim,
        );
        let (roll, pitch) = b.tilt();
        let expected = -(lim.accel / GRAVITY).atan();
        assert!(
            roll.abs() < 0.02 && (pitch - expected).abs() < 0.05,
            "{roll} {pitch}"
        );
        // Heading east (NED yaw 90 degrees), speeding up north: rolled left.
        b.yaw = core::f32::consts::FRAC_PI_2;
        let (roll, pitch) = b.tilt();
        assert!(
            pitch.abs() < 0.02 && (roll - expected).abs() < 0.05,
            "{roll} {pitch}"
        );
    }

    fn fly(body: &mut Body, c: Control, secs: f32) -> (f32, f32) {
        let lim = Limits::default();
        let (mut vmax, mut overshoot) = (0.0f32, 0.0f32);
        for _ in 0..(secs / 0.01) as usize {
            body.step(0.01, &c, &lim);
            vmax = vmax.max((body.vel.x.powi(2) + body.vel.y.powi(2)).sqrt());
            if let Control::Position { target, .. } = c {
                overshoot = overshoot.max(body.pos.x - target.x);
            }
        }
        (vmax, overshoot)
    }

    #[test]
    fn reaches_target_within_limits() {
        let mut b = Body::at_rest(Vec3::zeros(), 0.0);
        b.pos.z = -5.0;
        let target = Vec3::new(20.0, 0.0, -5.0);
        let (vmax, overshoot) = fly(&mut b, Control::Position { target, yaw: 2.0 }, 15.0);
        assert!((b.pos - target).norm() < 0.05, "{:?}", b.pos);
        assert!(vmax <= 5.0 + 1e-3 && vmax > 4.5);
        assert!(overshoot < 0.1);
        assert!((b.yaw - 2.0).abs() < 1e-3);
    }

    #[test]
    fn yaw_rate_and_accel_are_limited() {
        let lim = Limits::default();
        let mut b = Body::at_rest(Vec3::zeros(), 0.0);
        b.pos.z = -5.0;
        b.step(
            0.1,
            &Control::Position {
                target: Vec3::new(100.0, 0.0, -5.0),
                yaw: 3.0,
            },
            &lim,
        );
        assert!((b.vel.norm() - 0.3).abs() < 1e-4);
        assert!((b.yaw - 0.15).abs() < 1e-4);
    }

    #[test]
    fn ground_stops_descent_and_off_falls() {
        let mut b = Body::at_rest(Vec3::zeros(), 0.0);
        fly(
            &mut b,
            Control::Position {
                target: Vec3::new(0.0, 0.0, 5.0),
                yaw: 0.0,
            },
            5.0,
        );
        assert_eq!(b.pos.z, 0.0);
        assert!(b.on_ground());
        b.pos.z = -3.0;
        b.vel = Vec3::zeros();
        fly(&mut b, Control::Off, 3.0);
        assert_eq!(b.pos.z, 0.0);
        fly(
            &mut b,
            Control::Descend {
                target: Vec3::zeros(),
                speed: 1.0,
            },
            1.0,
        );
        assert!(b.on_ground());
    }

    #[test]
    fn gimbal_slews_at_rate() {
        let mut g = Gimbal::new(1.0);
        g.command(0.5);
        g.step(0.2);
        assert!((g.pitch - 0.2).abs() < 1e-6);
        g.step(1.0);
        assert_eq!(g.pitch, 0.5);
        g.command(f32::NAN);
        assert_eq!(g.target, 0.5);
        g.command(10.0);
        assert_eq!(g.target, hestia_core::camera::PITCH_MAX);
    }
}
