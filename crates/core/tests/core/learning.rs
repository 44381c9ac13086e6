//! The learner end to end on simulated pushes: errors, reload, and that it learns something.
use pushlearn_core::experiments::push::random_trials;
use pushlearn_core::learning::evaluate::evaluate;
use pushlearn_core::learning::learner::Learner;
use pushlearn_core::learning::params::LearnerParams;
use pushlearn_core::learning::predict::PredictError;
use pushlearn_core::sim::{ObjectKind, SceneConfig, Simulator};

fn sim() -> Simulator {
    Simulator::new(ObjectKind::Polyflap, SceneConfig::default())
}

#[test]
fn predictions_before_models_are_clear_errors() {
    let sim = sim();
    let trials = random_trials(&sim, 4, 11, None);
    let mut learner = Learner::new(LearnerParams {
        scaling_trials: 3,
        ..LearnerParams::default()
    });
    let t = &trials[3];
    assert_eq!(
        learner
            .predict_step(&t.motor_command, &t.steps[..3])
            .unwrap_err(),
        PredictError::NoScaling
    );
    for trial in &trials[..3] {
        learner.learn(trial.clone()).unwrap();
    }
    // Quantizers exist, machines not yet: the region has no model.
    let err = learner
        .predict_step(&t.motor_command, &t.steps[..3])
        .unwrap_err();
    assert!(
        matches!(err, PredictError::NoModel { region: 0 }),
        "{err:?}"
    );
    assert!(err.to_string().contains("no model yet for region 0"));
    learner.rebuild_stale().unwrap();
    assert!(
        learner
            .predict_step(&t.motor_command, &t.steps[..3])
            .is_ok()
    );
    // Bad queries are refused with the field named.
    let mut bad = t.steps[..3].to_vec();
    bad[1].object[2] = f64::NAN;
    match learner.predict_step(&t.motor_command, &bad).unwrap_err() {
        PredictError::Invalid { field, .. } => assert_eq!(field, "steps[1].object[2]"),
        e => panic!("{e:?}"),
    }
    assert!(matches!(
        learner.predict_step(&t.motor_command, &t.steps[..1]),
        Err(PredictError::Invalid { .. })
    ));
    // A trial learnt after the machines were extracted leaves them stale: their symbols may no
    // longer match the refitted quantizers, so the region refuses to predict until rebuilt
    // (before this guard, a shrunken output quantizer made the decoding index out of range).
    learner.learn(trials[3].clone()).unwrap();
    assert!(
        matches!(
            learner.predict_step(&t.motor_command, &t.steps[..3]),
            Err(PredictError::NoModel { region: 0 })
        ),
        "a stale region must not predict"
    );
    learner.rebuild_stale().unwrap();
    assert!(
        learner
            .predict_step(&t.motor_command, &t.steps[..3])
            .is_ok()
    );
}

#[test]
fn reloaded_learner_predicts_identically() {
    let sim = sim();
    let trials = random_trials(&sim, 14, 12, None);
    let mut learner = Learner::new(LearnerParams::default());
    for t in &trials[..12] {
        learner.learn(t.clone()).unwrap();
        learner.rebuild_stale().unwrap();
    }
    assert!(learner.leaves().len() >= 2, "φ = 10 trials split the root");
    let json = serde_json::to_string(&learner).unwrap();
    let back: Learner = serde_json::from_str(&json).unwrap();
    assert_eq!(back, learner);
    for t in &trials[12..] {
        let finger: Vec<_> = t.steps.iter().map(|s| s.finger).collect();
        assert_eq!(
            back.predict_trajectory(&t.motor_command, &t.steps[0].object, &finger),
            learner.predict_trajectory(&t.motor_command, &t.steps[0].object, &finger)
        );
        for end in 2..t.steps.len() {
            assert_eq!(
                back.predict_step(&t.motor_command, &t.steps[..end]),
                learner.predict_step(&t.motor_command, &t.steps[..end])
            );
        }
    }
}

#[test]
fn a_small_experiment_beats_persistence() {
    let sim = sim();
    let trials = random_trials(&sim, 60, 13, None);
    let validation = random_trials(&sim, 30, 14, None);
    let mut learner = Learner::new(LearnerParams {
        seed: 5,
        ..LearnerParams::default()
    });
    for t in trials {
        learner.learn(t).unwrap();
        learner.rebuild_stale().unwrap();
    }
    let ev = evaluate(&learner, &validation).unwrap();
    assert_eq!(ev.skipped, 0);
    let (model, persistence) = (ev.step.nrmse(), ev.persistence_step.nrmse());
    assert!(
        model < 0.8 * persistence,
        "one-step NRMSE {model} against persistence {persistence}"
    );
}

/// Each trial is predicted by its region's current model before it is learnt, and the errors
/// become the region's learning progress: recorded only once a model exists, bounded to 2w,
/// inherited by the children of a split, and the reward the policy reads (normErrorL when
/// asked for, as in the thesis).
#[test]
fn prequential_errors_drive_the_learning_progress_reward() {
    use pushlearn_core::learning::progress::{self, RewardKind};
    let sim = Simulator::new(ObjectKind::Polyflap, SceneConfig::varied());
    let trials = random_trials(&sim, 40, 5, None);
    let mut learner = Learner::new(LearnerParams::default());
    let window = learner.params().policy.progress.window;
    let mut recorded = 0;
    for (k, trial) in trials.iter().enumerate() {
        let region = learner.tree().route(&trial.motor_command);
        let before = learner.region(region).map_or(0, |m| m.errors.len());
        let expected = progress::prequential_error(&learner, trial);
        learner.learn(trial.clone()).unwrap();
        learner.rebuild_stale().unwrap();
        if k < 10 {
            // No scaling, then no machines: nothing to predict with.
            assert_eq!(expected, None, "trial {k}");
        }
        if let Some(e) = expected {
            recorded += 1;
            assert!(e.is_finite() && e >= 0.0);
            let after = &learner.region(region).unwrap().errors;
            // The new error is the region's last, or the region split and its child has it.
            let child = learner.tree().route(&trial.motor_command);
            let got = learner.region(child).unwrap().errors.last().copied();
            assert_eq!(got, Some(e), "trial {k}");
            assert!(
                after.len() <= 2 * window
                    && (after.len() > before || before == 2 * window || child != region)
            );
        }
    }
    assert!(recorded >= 25, "{recorded} errors recorded");
    let leaves = learner.leaves();
    let rewarded: Vec<f64> = leaves.iter().filter_map(|&r| learner.reward(r)).collect();
    assert!(!rewarded.is_empty());
    assert!(rewarded.iter().all(|r| r.is_finite() && *r >= 0.0));

    let mut thesis = learner.params().clone();
    thesis.policy.reward = RewardKind::NormErrorL;
    let mut reloaded: Learner =
        serde_json::from_value(serde_json::to_value(&learner).unwrap()).unwrap();
    assert_eq!(reloaded, learner);
    reloaded = Learner::new(thesis);
    for trial in &trials[..12] {
        reloaded.learn(trial.clone()).unwrap();
    }
    for r in reloaded.leaves() {
        assert_eq!(reloaded.reward(r), reloaded.region(r).unwrap().reward());
    }
}

#[test]
fn dropping_resident_trials_and_reading_them_back_learns_the_same() {
    let sim = sim();
    let trials = random_trials(&sim, 40, 21, None);
    let params = LearnerParams {
        phi: 5,
        max_region_trials: 8,
        min_region_share: 1.0 / 4.0,
        ..LearnerParams::default()
    };
    let refs = sim.action_space().reference_motors(512);
    let mut kept = Learner::new(params.clone());
    kept.set_reference_motors(refs.clone());
    let mut dropped = Learner::new(params);
    dropped.set_reference_motors(refs);
    for (k, t) in trials.iter().enumerate() {
        kept.learn_keyed(k as u64, t.clone()).unwrap();
        // The service's way: read back the trials the leaf learns from, learn, forget them.
        for key in dropped.missing_trials(&t.motor_command) {
            dropped.add_resident(key, &trials[key as usize]);
        }
        dropped.learn_keyed(k as u64, t.clone()).unwrap();
        if k % 7 == 6 {
            dropped.rebuild_stale().unwrap();
            kept.rebuild_stale().unwrap();
            dropped.drop_resident();
        }
    }
    assert_eq!(dropped, kept);
    // Bounded: at most 1 / min_region_share leaves, at most max_region_trials per region, and
    // only the reservoirs' trials resident.
    assert!(kept.leaves().len() <= 4, "{} leaves", kept.leaves().len());
    assert!(kept.leaves().len() >= 2);
    let held: usize = kept
        .leaves()
        .iter()
        .map(|&r| kept.region(r).unwrap().trials.len())
        .sum();
    assert!(kept.regions().iter().all(|r| r.trials.len() <= 8));
    assert_eq!(kept.resident_len(), held);
    let counted: usize = kept
        .leaves()
        .iter()
        .map(|&r| kept.region(r).unwrap().trial_count)
        .sum();
    assert!(counted <= 40 && kept.trials_learnt() == 40, "{counted}");
    // Some leaf learnt more trials than its reservoir holds: the reservoir was exercised.
    assert!(
        kept.leaves()
            .iter()
            .any(|&r| kept.region(r).unwrap().trial_count > 8),
        "no reservoir filled"
    );
    // A learner that does not hold a leaf's trials refuses to touch it rather than guess.
    let mut cold = kept.clone();
    cold.drop_resident();
    let t = &trials[0];
    assert!(!cold.missing_trials(&t.motor_command).is_empty());
    assert!(cold.learn_keyed(100, t.clone()).is_err());
}

#[test]
fn head_and_region_rows_reassemble_the_learner() {
    let sim = sim();
    let trials = random_trials(&sim, 25, 22, None);
    let mut learner = Learner::new(LearnerParams::default());
    for t in &trials {
        learner.learn(t.clone()).unwrap();
    }
    learner.rebuild_stale().unwrap();
    let head = serde_json::to_string(&learner.head()).unwrap();
    let regions: Vec<(usize, String)> = learner
        .region_handles()
        .iter()
        .enumerate()
        .map(|(id, r)| (id, serde_json::to_string(r.as_ref()).unwrap()))
        .collect();
    let back = Learner::from_parts(
        serde_json::from_str(&head).unwrap(),
        regions
            .iter()
            .map(|(id, r)| (*id, std::sync::Arc::new(serde_json::from_str(r).unwrap()))),
    );
    assert_eq!(back, learner);
    // Only what changed is named for writing.
    let mut again = back.clone();
    assert!(again.take_changed().is_empty());
    for key in again.missing_trials(&trials[0].motor_command) {
        again.add_resident(key, &trials[key as usize]);
    }
    again.learn_keyed(99, trials[0].clone()).unwrap();
    let changed = again.take_changed().regions;
    assert!(!changed.is_empty() && changed.len() <= 3, "{changed:?}");
}
