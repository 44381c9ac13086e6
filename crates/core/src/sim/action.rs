//! The action space of thesis §6.2.1: 18 start poses of the finger around the object's
//! standing side and a push angle of 60–120° in the table plane, mapped to the motor command m.
//!
//! Our reading of the thesis (its Fig. 33 shows the start poses only as spheres):
//! - The 18 start poses are a grid of 6 heights × 3 lateral offsets facing the standing side
//!   (the polyflap's wall, the box's +y face), `start_gap` away from it: start pose
//!   k = height index · 3 + offset index, lowest first (heights and offsets are
//!   [`SceneConfig`] fractions of the object's height and width). Heights matter most to the
//!   behaviour (see [`super::scene`]), hence more of them than offsets.
//! - The angle θ is the push direction in the table plane measured from the object's x axis:
//!   the finger moves along u(θ) = (cos θ, −sin θ, 0), so 90° is straight at the side and 60°
//!   or 120° cross it obliquely.
//! - The motor command m is the finger's target pose (Def. 5): the start position plus
//!   `push_length`·u(θ), with the finger's orientation yaw = atan2(u_y, u_x) (the finger is a
//!   sphere: its orientation only carries the push direction). m thus determines θ (from its
//!   yaw) and the start pose (m − push_length·u(θ)): different actions give different m.
use rand::Rng;

use super::scene::{ObjectKind, SceneConfig, object_extent};
use crate::trial::{Action, Pose};

/// Start positions and the push geometry of one object's scene.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionSpace {
    /// Finger centre at each start pose (m, table frame).
    starts: Vec<[f64; 3]>,
    angle_min_deg: f64,
    angle_max_deg: f64,
    push_length: f64,
}

impl ActionSpace {
    pub fn new(kind: ObjectKind, cfg: &SceneConfig) -> Self {
        let (width, height, face_y) = object_extent(kind, cfg);
        let y = face_y + cfg.start_gap + cfg.finger_radius;
        let mut starts = Vec::with_capacity(cfg.start_heights.len() * cfg.start_offsets.len());
        for h in &cfg.start_heights {
            for o in &cfg.start_offsets {
                starts.push([o * width, y, h * height]);
            }
        }
        ActionSpace {
            starts,
            angle_min_deg: cfg.angle_min_deg,
            angle_max_deg: cfg.angle_max_deg,
            push_length: cfg.push_length,
        }
    }

    /// Number of start poses (18 with the defaults).
    pub fn start_poses(&self) -> usize {
        self.starts.len()
    }

    pub fn angle_range_deg(&self) -> (f64, f64) {
        (self.angle_min_deg, self.angle_max_deg)
    }

    /// A uniformly random action: start pose and angle.
    pub fn sample(&self, rng: &mut impl Rng) -> Action {
        let start_pose = rng.random_range(0..self.starts.len());
        let angle_deg = if self.angle_max_deg > self.angle_min_deg {
            rng.random_range(self.angle_min_deg..self.angle_max_deg)
        } else {
            self.angle_min_deg
        };
        Action {
            start_pose,
            angle_deg,
        }
    }

    /// About `n` motor commands spread evenly over the space (every start pose, angles at the
    /// midpoints of equal steps): what a region's share of the action space is measured on.
    pub fn reference_motors(&self, n: usize) -> Vec<Pose> {
        let per_start = (n / self.starts.len().max(1)).max(1);
        let mut out = Vec::with_capacity(per_start * self.starts.len());
        for start_pose in 0..self.starts.len() {
            for k in 0..per_start {
                let f = (k as f64 + 0.5) / per_start as f64;
                let angle_deg = self.angle_min_deg + f * (self.angle_max_deg - self.angle_min_deg);
                out.push(self.motor_command(&Action {
                    start_pose,
                    angle_deg,
                }));
            }
        }
        out
    }

    /// Unit push direction in the table plane for an angle (degrees).
    pub fn direction(angle_deg: f64) -> [f64; 2] {
        let a = angle_deg.to_radians();
        [a.cos(), -a.sin()]
    }

    /// The finger's pose at the start of the push. An out-of-range start index is clamped to
    /// the last start pose (actions from [`ActionSpace::sample`] are always in range; use
    /// [`ActionSpace::check`] on actions from elsewhere).
    pub fn start_pose(&self, a: &Action) -> Pose {
        let s = self.starts[a.start_pose.min(self.starts.len() - 1)];
        let [ux, uy] = Self::direction(a.angle_deg);
        [s[0], s[1], s[2], 0.0, 0.0, uy.atan2(ux)]
    }

    /// m: the target pose of the finger at the end of its straight path.
    pub fn motor_command(&self, a: &Action) -> Pose {
        let mut p = self.start_pose(a);
        let [ux, uy] = Self::direction(a.angle_deg);
        p[0] += self.push_length * ux;
        p[1] += self.push_length * uy;
        p
    }

    /// Refuses actions outside this space, naming the field.
    pub fn check(&self, a: &Action) -> Result<(), crate::trial::TrialError> {
        if a.start_pose >= self.starts.len() {
            return Err(crate::trial::TrialError {
                field: "action.start_pose".into(),
                message: format!(
                    "is {}, the scene has start poses 0..{}",
                    a.start_pose,
                    self.starts.len()
                ),
            });
        }
        if !(a.angle_deg.is_finite()
            && a.angle_deg >= self.angle_min_deg
            && a.angle_deg <= self.angle_max_deg)
        {
            return Err(crate::trial::TrialError {
                field: "action.angle_deg".into(),
                message: format!(
                    "is {}, must be within {}..{}",
                    a.angle_deg, self.angle_min_deg, self.angle_max_deg
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn eighteen_start_poses_facing_the_wall() {
        let cfg = SceneConfig::default();
        let space = ActionSpace::new(ObjectKind::Polyflap, &cfg);
        assert_eq!(space.start_poses(), 18);
        for k in 0..18 {
            let a = Action {
                start_pose: k,
                angle_deg: 90.0,
            };
            let s = space.start_pose(&a);
            let m = space.motor_command(&a);
            // Starts in front of the wall's inner face, ends behind it, straight along −y.
            assert!(s[1] > cfg.finger_radius && m[1] < 0.0);
            assert!((s[0] - m[0]).abs() < 1e-12);
            assert!((s[1] - m[1] - cfg.push_length).abs() < 1e-12);
        }
        assert!(
            space
                .check(&Action {
                    start_pose: 18,
                    angle_deg: 90.0
                })
                .is_err()
        );
        assert!(
            space
                .check(&Action {
                    start_pose: 0,
                    angle_deg: 121.0
                })
                .is_err()
        );
    }

    #[test]
    fn motor_command_identifies_the_action() {
        let space = ActionSpace::new(ObjectKind::Box, &SceneConfig::default());
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let actions: Vec<Action> = (0..300).map(|_| space.sample(&mut rng)).collect();
        for a in &actions {
            space.check(a).unwrap();
            let m = space.motor_command(a);
            // Recover θ from the yaw and the start from m − L·u(θ).
            let theta = -m[5].to_degrees();
            assert!((theta - a.angle_deg).abs() < 1e-9);
            let [ux, uy] = ActionSpace::direction(theta);
            let start = [m[0] - 0.1 * ux, m[1] - 0.1 * uy, m[2]];
            let s = space.start_pose(a);
            assert!((start[0] - s[0]).abs() < 1e-12 && (start[1] - s[1]).abs() < 1e-12);
        }
        for (i, a) in actions.iter().enumerate() {
            for b in &actions[i + 1..] {
                if a != b {
                    assert_ne!(space.motor_command(a), space.motor_command(b));
                }
            }
        }
    }
}
