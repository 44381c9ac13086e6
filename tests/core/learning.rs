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
