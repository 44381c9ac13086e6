//! The learner end to end on simulated pushes: errors, reload, and that it learns something.
use pushlearn::experiments::push::random_trials;
use pushlearn::learning::evaluate::evaluate;
use pushlearn::learning::learner::{Learner, LearnerParams};
use pushlearn::learning::predict::PredictError;
use pushlearn::sim::{ObjectKind, SceneConfig, Simulator};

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
    use pushlearn::learning::progress::{self, RewardKind};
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
