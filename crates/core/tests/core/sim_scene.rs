//! The simulated scene does what the thesis's scene did: pushes low slide the object, pushes
//! at mid height flip it over, pushes at the top tilt it and let it fall back; the same seed
//! gives the same trial; nothing sinks into the table or goes non-finite.
use pushlearn_core::features::SYMBOLS;
use pushlearn_core::geometry::tilt;
use pushlearn_core::sim::{ObjectKind, SceneConfig, Simulator};
use pushlearn_core::trial::{Action, Behavior, TrialLimits};

/// Start pose index of (height row, lateral column) in the default 6 × 3 grid.
fn start(row: usize, col: usize) -> usize {
    row * 3 + col
}

fn polyflap() -> Simulator {
    Simulator::new(ObjectKind::Polyflap, SceneConfig::default())
}

#[test]
fn low_central_push_slides_the_polyflap_forward() {
    let sim = polyflap();
    let a = Action {
        start_pose: start(0, 1),
        angle_deg: 90.0,
    };
    let t = sim.run(&a, 1);
    assert_eq!(t.behavior, Some(Behavior::Sliding));
    let first = t.steps[0].object;
    let last = t.steps.last().unwrap().object;
    // Pushed towards −y: it moved several centimetres that way, stayed upright, barely turned.
    assert!(last[1] - first[1] < -0.03, "moved {} m", last[1] - first[1]);
    assert!((last[0] - first[0]).abs() < 0.005);
    assert!(tilt(&last) < 0.05);
    assert!(last[5].abs() < 0.05, "yaw {}", last[5]);
    let symbols = t.symbols.as_ref().unwrap();
    assert!(
        symbols.iter().filter(|&&s| s == 0.5).count() > 20,
        "{symbols:?}"
    );
    assert!(!symbols.contains(&-1.0));
}

/// "High" as opposed to the sliding pushes: 0.55 and 0.75 of the wall's height. Pushed at the
/// very top (0.95, 1.0) the wall slips under the finger before the balance point (see the
/// tilting test).
#[test]
fn high_push_flips_the_polyflap() {
    let sim = polyflap();
    for row in [2, 3] {
        let t = sim.run(
            &Action {
                start_pose: start(row, 1),
                angle_deg: 90.0,
            },
            1,
        );
        assert_eq!(t.behavior, Some(Behavior::Flipping), "row {row}");
        // It fell over forwards onto its wall: a roll of +90° about the fold.
        let last = t.steps.last().unwrap().object;
        assert!((tilt(&last) - std::f64::consts::FRAC_PI_2).abs() < 0.1);
        assert!(last[3] > 1.4, "roll {}", last[3]);
        assert!(t.symbols.as_ref().unwrap().contains(&1.0));
    }
}

#[test]
fn top_push_tilts_the_polyflap_and_it_falls_back() {
    let sim = polyflap();
    let t = sim.run(
        &Action {
            start_pose: start(5, 1),
            angle_deg: 90.0,
        },
        1,
    );
    assert_eq!(t.behavior, Some(Behavior::Tilting));
    let max = t.steps.iter().map(|s| tilt(&s.object)).fold(0.0, f64::max);
    assert!(max > 15f64.to_radians(), "max tilt {max}");
    assert!(tilt(&t.steps.last().unwrap().object) < 0.02);
    let s = t.symbols.as_ref().unwrap();
    let up = s.iter().position(|&v| v == 1.0).unwrap();
    let down = s.iter().position(|&v| v == -1.0).unwrap();
    assert!(up < down, "{s:?}");
}

#[test]
fn the_box_slides_low_and_tips_high() {
    let sim = Simulator::new(ObjectKind::Box, SceneConfig::default());
    let low = sim.run(
        &Action {
            start_pose: start(0, 1),
            angle_deg: 90.0,
        },
        0,
    );
    assert_eq!(low.behavior, Some(Behavior::Sliding));
    let high = sim.run(
        &Action {
            start_pose: start(4, 1),
            angle_deg: 90.0,
        },
        0,
    );
    assert_eq!(high.behavior, Some(Behavior::Flipping));
}

#[test]
fn same_action_and_seed_give_the_same_trial() {
    let cfg = SceneConfig {
        start_jitter: 0.002,
        ..SceneConfig::default()
    };
    let sim = Simulator::new(ObjectKind::Polyflap, cfg);
    let a = Action {
        start_pose: 10,
        angle_deg: 71.3,
    };
    let t1 = sim.run(&a, 42);
    let t2 = sim.run(&a, 42);
    assert_eq!(
        serde_json::to_string(&t1).unwrap(),
        serde_json::to_string(&t2).unwrap()
    );
    // The seed drives the start jitter: another seed, another start.
    let t3 = sim.run(&a, 43);
    assert_ne!(t1.steps[0].object, t3.steps[0].object);
    // Actions from outside the space are refused by try_run, naming the field.
    let bad = Action {
        start_pose: 18,
        angle_deg: 90.0,
    };
    assert_eq!(sim.try_run(&bad, 0).unwrap_err().field, "action.start_pose");
    assert_eq!(sim.try_run(&a, 42).unwrap(), t1);
}

#[test]
fn trials_across_the_action_space_are_sane() {
    use rand::SeedableRng;
    let sim = polyflap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let limits = TrialLimits::default();
    for _ in 0..24 {
        let a = sim.action_space().sample(&mut rng);
        let t = sim.run(&a, 0);
        t.validate(&limits).unwrap();
        assert!(
            (30..=80).contains(&t.steps.len()),
            "{} steps",
            t.steps.len()
        );
        assert_eq!(t.motor_command, sim.action_space().motor_command(&a));
        assert_eq!(t.steps[0].finger, sim.action_space().start_pose(&a));
        // The finger ends on its target.
        let end = t.steps.last().unwrap().finger;
        for (e, m) in end.iter().zip(&t.motor_command) {
            assert!((e - m).abs() < 1e-9);
        }
        for s in &t.steps {
            assert!(sim.sink_depth(&s.object) < 0.001, "{:?}", s.object);
        }
        assert!(
            t.symbols
                .as_ref()
                .unwrap()
                .iter()
                .all(|s| SYMBOLS.contains(s))
        );
    }
}

/// Each behaviour owns a third of the start poses, whatever the angle: over random actions
/// each is about a third of the trials (the issue asks for at least 10% each).
#[test]
fn each_behaviour_owns_two_height_rows() {
    let sim = polyflap();
    let expected = [
        Behavior::Sliding,
        Behavior::Sliding,
        Behavior::Flipping,
        Behavior::Flipping,
        Behavior::Tilting,
        Behavior::Tilting,
    ];
    let mut wrong = Vec::new();
    for (row, want) in expected.iter().enumerate() {
        for col in 0..3 {
            for angle in [62.0, 90.0, 118.0] {
                let a = Action {
                    start_pose: start(row, col),
                    angle_deg: angle,
                };
                let got = sim.run(&a, 0).behavior.unwrap();
                if got != *want {
                    wrong.push((row, col, angle, got));
                }
            }
        }
    }
    // At 0.95 of the height a few oblique pushes flip instead (see the scene docs).
    assert!(wrong.len() <= 3, "{wrong:?}");
    assert!(
        wrong.iter().all(|w| w.0 == 4 && w.3 == Behavior::Flipping),
        "{wrong:?}"
    );
}

/// The varied scene (the commands' default): every behaviour stays common, the lowest pushes
/// still always slide, and near the boundaries (0.55 of the height: slide or flip; the top
/// rows: flip or fall back) the same start pose gives different behaviours, which is what
/// active learning has to find. The same seed gives the same trial; another seed other physics.
#[test]
fn the_varied_scene_makes_boundary_poses_uncertain() {
    use rand::SeedableRng;
    let sim = Simulator::new(ObjectKind::Polyflap, SceneConfig::varied());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let mut by_pose = [[0usize; 3]; 18];
    let n = 360;
    for k in 0..n {
        let a = sim.action_space().sample(&mut rng);
        let b = sim.run(&a, k).behavior.unwrap();
        by_pose[a.start_pose][b as usize] += 1;
    }
    let total: Vec<usize> = (0..3).map(|b| by_pose.iter().map(|p| p[b]).sum()).collect();
    for (b, &c) in total.iter().enumerate() {
        assert!(
            c * 10 >= n as usize,
            "behaviour {b}: {c} of {n} ({by_pose:?})"
        );
    }
    // The two lowest rows (poses 0–5) slide nearly always: easy regions stay easy.
    let low: usize = by_pose[..6].iter().map(|p| p[0]).sum();
    let low_all: usize = by_pose[..6].iter().flatten().sum();
    assert!(low * 10 >= low_all * 9, "{by_pose:?}");
    // A start pose is uncertain when its second most common behaviour has ≥ 15% of its trials.
    let uncertain = by_pose
        .iter()
        .filter(|p| {
            let mut c = **p;
            c.sort_unstable();
            let all: usize = c.iter().sum();
            all > 0 && c[1] * 100 >= 15 * all
        })
        .count();
    assert!(
        uncertain >= 6,
        "{uncertain} uncertain start poses: {by_pose:?}"
    );

    let a = Action {
        start_pose: 13,
        angle_deg: 84.0,
    };
    assert_eq!(sim.run(&a, 5), sim.run(&a, 5));
    assert_ne!(sim.physics(5), sim.physics(6));
    // The fixed scene's physics do not depend on the seed.
    assert_eq!(polyflap().physics(5), polyflap().physics(6));
}
