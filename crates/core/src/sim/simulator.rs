//! One push in rapier3d: a table, a spherical finger on a kinematic position-based body moving
//! at constant speed along a straight line to the motor command, and the object (thesis ch. 3,
//! §6.2.1; DESIGN §7).
//!
//! Each trial builds a fresh rapier world, so a trial depends only on its action, its seed (its
//! start jitter and, in a varied scene, its physics) and the configuration: with rapier's `enhanced-determinism` the same inputs give the same bits.
//! rapier3d works in f32 glam types; poses are converted to f64 nalgebra at this edge and
//! recorded in our 6-D form. Poses are recorded every `steps_per_record` physics steps from
//! t = 0, while the finger moves and then until the object rests (or `max_settle_time`).
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, MassProperties, PhysicsWorld, Pose as RPose,
    RigidBodyBuilder, RigidBodyHandle, SharedShape, Vector,
};

use super::action::ActionSpace;
use super::scene::{Cuboid, ObjectKind, SceneConfig, object_cuboids, object_mass};
use super::variation::TrialPhysics;
use crate::features::{behavior, motion_symbols};
use crate::geometry::{isometry_to_pose, pose_to_isometry};
use crate::trial::{Action, Pose, Step, Trial};

/// Builds and runs pushes of one object.
#[derive(Clone, Debug)]
pub struct Simulator {
    kind: ObjectKind,
    cfg: SceneConfig,
    space: ActionSpace,
    cuboids: Vec<Cuboid>,
}

impl Simulator {
    /// A simulator for `kind`. The configuration should pass [`SceneConfig::validate`]; the CLI
    /// checks it, library callers with hand-made configs should too.
    pub fn new(kind: ObjectKind, cfg: SceneConfig) -> Self {
        let space = ActionSpace::new(kind, &cfg);
        let cuboids = object_cuboids(kind, &cfg);
        Simulator {
            kind,
            cfg,
            space,
            cuboids,
        }
    }

    pub fn kind(&self) -> ObjectKind {
        self.kind
    }

    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    pub fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    /// The object's shape in its body frame.
    pub fn cuboids(&self) -> &[Cuboid] {
        &self.cuboids
    }

    /// How far (m) the object at `pose` reaches below the table top (0 when it does not).
    pub fn sink_depth(&self, pose: &Pose) -> f64 {
        let iso = pose_to_isometry(pose);
        let mut min_z = f64::INFINITY;
        for c in &self.cuboids {
            for p in c.corners() {
                let w = iso * nalgebra::Point3::new(p[0], p[1], p[2]);
                min_z = min_z.min(w.z);
            }
        }
        (-min_z).max(0.0)
    }

    /// The object's start pose: p0 = 0, shifted by `start_jitter` when configured.
    fn start_object_pose(&self, seed: u64) -> Pose {
        let mut pose = [0.0; 6];
        if self.cfg.start_jitter > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // Validated finite and > 0 by SceneConfig::validate, so Normal::new cannot fail;
            // fall back to no jitter rather than panic on a hand-made config.
            if let Ok(n) = Normal::new(0.0, self.cfg.start_jitter) {
                pose[0] = n.sample(&mut rng);
                pose[1] = n.sample(&mut rng);
                // A millimetre of shift goes with about half a degree of yaw.
                pose[5] = 10.0 * n.sample(&mut rng);
            }
        }
        pose
    }

    /// The physics of the trial with this seed: the configured values, or a draw around them
    /// in a varied scene.
    pub fn physics(&self, seed: u64) -> TrialPhysics {
        let cfg = &self.cfg;
        let nominal = TrialPhysics {
            friction: cfg.friction,
            finger_friction: cfg.finger_friction,
            mass: object_mass(self.kind, cfg),
            payload_mass: 0.0,
            payload_at: [0.0; 3],
            finger_speed: cfg.finger_speed,
        };
        match &cfg.variation {
            Some(v) => v.draw(nominal, &self.cuboids, seed),
            None => nominal,
        }
    }

    /// [`Simulator::run`] for an action from outside (a server, a file): refuses a start pose
    /// or angle outside the action space instead of clamping it.
    pub fn try_run(&self, action: &Action, seed: u64) -> Result<Trial, crate::trial::TrialError> {
        self.space.check(action)?;
        Ok(self.run(action, seed))
    }

    /// Simulates one push and returns the trial with its behaviour and motion symbols.
    /// The action should come from this simulator's [`ActionSpace`]: an out-of-range start
    /// pose is clamped to the last one (see [`Simulator::try_run`]).
    pub fn run(&self, action: &Action, seed: u64) -> Trial {
        let cfg = &self.cfg;
        let physics = self.physics(seed);
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = cfg.dt as f32;
        // Our objects are ~10 cm: scale rapier's tolerances (linear slop, prediction distance)
        // to a decimetre rather than a metre.
        ip.length_unit = 0.1;
        // Speculative contacts 1 cm ahead (rapier's default is 2 mm at this length unit): a
        // tilted polyflap falling back slaps its base's far edge onto the table at ~0.4 m/s,
        // 3 mm per step, and would otherwise reach 2.6 mm into it before the contact exists.
        ip.normalized_prediction_distance = 0.1;

        // The table: a thick slab whose top is z = 0.
        world.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)),
            ColliderBuilder::cuboid(1.0, 1.0, 0.05).friction(physics.friction as f32),
        );

        let start_obj = self.start_object_pose(seed);
        let shapes: Vec<(RPose, SharedShape)> = self
            .cuboids
            .iter()
            .map(|c| {
                (
                    RPose::from_translation(vec3(c.center)),
                    SharedShape::cuboid(c.half[0] as f32, c.half[1] as f32, c.half[2] as f32),
                )
            })
            .collect();
        let mut body = RigidBodyBuilder::dynamic()
            .pose(to_rapier(&start_obj))
            // No CCD: the speculative contacts below suffice at these speeds; with CCD on,
            // 500 random trials came out bit for bit the same, only slower.
            .ccd_enabled(false);
        if physics.payload_mass > 0.0 {
            // A point mass fixed to the object: rapier adds it to the collider's mass
            // properties (parallel-axis theorem), which moves the centre of mass.
            body = body.additional_mass_properties(MassProperties::new(
                vec3(physics.payload_at),
                physics.payload_mass as f32,
                Vector::ZERO,
            ));
        }
        let (object, _) = world.insert(
            body,
            ColliderBuilder::compound(shapes)
                .mass(physics.mass as f32)
                .friction(physics.friction as f32),
        );

        let start = self.space.start_pose(action);
        let target = self.space.motor_command(action);
        let (finger, _) = world.insert(
            RigidBodyBuilder::kinematic_position_based().pose(to_rapier(&start)),
            ColliderBuilder::ball(cfg.finger_radius as f32)
                .friction(physics.finger_friction as f32)
                .friction_combine_rule(CoefficientCombineRule::Min),
        );

        let dir = [
            target[0] - start[0],
            target[1] - start[1],
            target[2] - start[2],
        ];
        let path = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let push_steps = (path / (physics.finger_speed * cfg.dt)).ceil().max(1.0) as usize;
        let per_record = cfg.steps_per_record();
        let rest_records = (cfg.rest_time * cfg.record_hz).ceil().max(1.0) as usize;
        let max_steps = push_steps + (cfg.max_settle_time / cfg.dt).ceil() as usize;

        let finger_at = |k: usize| -> Pose {
            let s = (k.min(push_steps) as f64) / push_steps as f64;
            [
                start[0] + s * dir[0],
                start[1] + s * dir[1],
                start[2] + s * dir[2],
                start[3],
                start[4],
                start[5],
            ]
        };

        let mut steps = vec![Step {
            finger: start,
            object: object_pose(&world, object),
        }];
        let mut resting = 0;
        let mut k = 0;
        while k < max_steps {
            k += 1;
            let f = finger_at(k);
            if let Some(b) = world.bodies.get_mut(finger) {
                b.set_next_kinematic_translation(vec3([f[0], f[1], f[2]]));
            }
            world.step();
            if k % per_record != 0 {
                continue;
            }
            steps.push(Step {
                finger: f,
                object: object_pose(&world, object),
            });
            if k >= push_steps {
                let (v, w) = speeds(&world, object);
                if v < cfg.rest_speed as f32 && w < cfg.rest_angular_speed as f32 {
                    resting += 1;
                    if resting >= rest_records {
                        break;
                    }
                } else {
                    resting = 0;
                }
            }
        }

        let mut trial = Trial {
            motor_command: target,
            action: Some(*action),
            steps,
            behavior: None,
            symbols: None,
        };
        trial.behavior = Some(behavior(&trial, &cfg.labels));
        trial.symbols = Some(motion_symbols(&trial, &cfg.labels));
        trial
    }
}

fn vec3(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

fn to_rapier(p: &Pose) -> RPose {
    let iso = pose_to_isometry(p);
    let q = iso.rotation.quaternion();
    RPose::from_parts(
        vec3([p[0], p[1], p[2]]),
        rapier3d::glamx::Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

fn object_pose(world: &PhysicsWorld, h: RigidBodyHandle) -> Pose {
    let Some(b) = world.bodies.get(h) else {
        return [f64::NAN; 6];
    };
    let p = b.position();
    let t = p.translation;
    let r = p.rotation;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(
        r.w as f64, r.x as f64, r.y as f64, r.z as f64,
    ));
    isometry_to_pose(&Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        q,
    ))
}

fn speeds(world: &PhysicsWorld, h: RigidBodyHandle) -> (f32, f32) {
    match world.bodies.get(h) {
        Some(b) => (b.linvel().length(), b.angvel().length()),
        None => (0.0, 0.0),
    }
}
