//! The learner as the service's training job (DESIGN §1 and §5): one [`Learner`] per scene,
//! fed the scene's trials in arrival order, its stale machines re-extracted after each batch,
//! persisted and published as an immutable [`SceneModel`].
//!
//! Why one learner per scene and not per region: a trial can make its region split
//! (criterion Γ), and the children inherit the parent's quantizers, so the region tree and the
//! regions' models change together. The queue is therefore kept per scene (under the root
//! region's id) and a job learns a batch of the scene's trials; what stays per region is the
//! expensive part — only the regions a batch touched get their machines re-extracted.
//!
//! A job starts from the published model (a clone: readers keep the old snapshot until the new
//! one is swapped in), so a crash between two jobs loses nothing: the model row and the
//! closing of its queue rows are one transaction, and unclosed rows are learnt again.
//!
//! Prequential validation: every arriving trial is predicted by the published model *before*
//! it is learnt (one-step and long-term, against persistence), which gives the validation error
//! over time that the dashboard draws without holding out trials the robot paid for. The model
//! is the one serving when the batch started: mid-batch, the learner's machines are stale.
//!
//! Persistence: MessagePack (`rmp-serde`, named fields) rather than JSON — a learner holds
//! its trials' features, about 2,000 numbers per trial, and MessagePack keeps an f64 in 9
//! bytes, exactly, NaN included.
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{JobError, JobInput, JobOutput, Models, RegionModel, TrainedModel, TrainingJob};
use crate::learning::evaluate::evaluate;
use crate::learning::learner::{Learner, LearnerParams};
use crate::metrics::{Metrics, RegionLabels, SceneLabels};
use crate::store::SceneRow;
use crate::trial::Trial;

/// The `format` of the model rows this job writes; a row of any other format is refused at
/// load time (and relearnt).
pub const MODEL_FORMAT: &str = "pushlearn-learner-v1+msgpack";

/// Validation points the re-anchoring rate is averaged over.
const REANCHOR_WINDOW: usize = 20;

/// One trial predicted before it was learnt.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationPoint {
    /// Trials learnt before this one.
    pub trial: usize,
    pub nrmse_step: f64,
    pub persistence_step: f64,
    pub nrmse_long: f64,
    pub persistence_long: f64,
    /// Share of the long-term prediction's steps that were re-anchored.
    pub reanchor_rate: f64,
}

/// What the service publishes for a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneModel {
    pub learner: Learner,
    pub validation: Vec<ValidationPoint>,
}

impl SceneModel {
    pub fn new(params: LearnerParams) -> SceneModel {
        SceneModel {
            learner: Learner::new(params),
            validation: Vec::new(),
        }
    }

    pub fn encode(&self) -> Result<Vec<u8>, rmp_serde::encode::Error> {
        rmp_serde::to_vec_named(self)
    }

    pub fn decode(format: &str, blob: &[u8]) -> Result<SceneModel, JobError> {
        if format != MODEL_FORMAT {
            return Err(format!("model format {format:?} is not {MODEL_FORMAT:?}").into());
        }
        Ok(rmp_serde::from_slice(blob)?)
    }

    /// The published model of a scene, if any.
    pub fn of(models: &Models, scene_id: i64) -> Option<&SceneModel> {
        models
            .regions
            .get(&(scene_id, super::ROOT_REGION))
            .and_then(|s| s.model.downcast_ref::<SceneModel>())
    }

    /// The errors of this model's predictions of `trial`, if it can predict it.
    fn validation_point(&self, trial: &Trial) -> Option<ValidationPoint> {
        let ev = evaluate(&self.learner, std::slice::from_ref(trial)).ok()?;
        if ev.skipped > 0 || ev.step.steps() == 0 || ev.long_steps == 0 {
            return None;
        }
        Some(ValidationPoint {
            trial: self.learner.trials_learnt(),
            nrmse_step: ev.step.nrmse(),
            persistence_step: ev.persistence_step.nrmse(),
            nrmse_long: ev.long.nrmse(),
            persistence_long: ev.persistence_long.nrmse(),
            reanchor_rate: ev.reanchored as f64 / ev.long_steps as f64,
        })
    }

    /// Mean re-anchoring rate over the latest validation points.
    pub fn reanchor_rate(&self) -> Option<f64> {
        let recent = &self.validation[self.validation.len().saturating_sub(REANCHOR_WINDOW)..];
        (!recent.is_empty())
            .then(|| recent.iter().map(|v| v.reanchor_rate).sum::<f64>() / recent.len() as f64)
    }
}

/// The learner's training job.
pub struct LearnerJob {
    /// Parameters of a scene whose settings name none.
    pub params: LearnerParams,
}

impl LearnerJob {
    pub fn new(params: LearnerParams) -> LearnerJob {
        LearnerJob { params }
    }

    /// The scene's learner parameters: its `settings.learner` object (any subset of
    /// `LearnerParams`'s fields) over the job's defaults.
    pub fn params_for(&self, scene: &SceneRow) -> Result<LearnerParams, JobError> {
        let Some(overrides) = scene.settings.get("learner") else {
            return Ok(self.params.clone());
        };
        let mut base = serde_json::to_value(&self.params)?;
        merge(&mut base, overrides);
        serde_json::from_value(base)
            .map_err(|e| format!("scene {:?}: settings.learner: {e}", scene.name).into())
    }
}

fn merge(base: &mut serde_json::Value, over: &serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                merge(b.entry(k.clone()).or_insert(serde_json::Value::Null), v);
            }
        }
        (b, o) => *b = o.clone(),
    }
}

impl TrainingJob for LearnerJob {
    fn run(&self, input: JobInput) -> Result<JobOutput, JobError> {
        let rebuild = input.items.iter().any(|i| i.reason == "rebuild");
        let retrain = input.items.iter().any(|i| i.reason == "retrain");
        let published = SceneModel::of(&input.current, input.scene.id);
        let mut model = match published {
            Some(m) if !rebuild => m.clone(),
            _ => SceneModel::new(self.params_for(&input.scene)?),
        };
        let mut refused = Vec::new();
        let count = input.trials.len();
        for stored in input.trials {
            // Validated against the model the service was serving when the trial arrived,
            // not the one half-way through this batch (whose machines are stale).
            if let Some(p) = published.filter(|_| !rebuild) {
                model.validation.extend(p.validation_point(&stored.trial));
            }
            // Trials were validated on arrival; one the learner still refuses (its limits
            // are configurable separately) is reported, not retried forever.
            if let Err(e) = model.learner.learn(stored.trial) {
                refused.push(format!("trial {}: {e}", stored.id));
            }
        }
        if retrain {
            model.learner.mark_all_stale();
        }
        let rebuilt = model.learner.rebuild_stale()?;
        let blob = model.encode()?;
        let mut message = format!(
            "{} trial(s) learnt{}, {} region(s) re-extracted, {} trials in the learner, {} bytes",
            count - refused.len(),
            if rebuild { " from scratch" } else { "" },
            rebuilt,
            model.learner.trials_learnt(),
            blob.len()
        );
        if !refused.is_empty() {
            message.push_str("; refused: ");
            message.push_str(&refused.join("; "));
        }
        Ok(JobOutput {
            model: Some(TrainedModel {
                format: MODEL_FORMAT.to_owned(),
                blob,
                live: Arc::new(model),
            }),
            message: Some(message),
        })
    }

    fn load(&self, format: &str, blob: &[u8]) -> Result<Arc<RegionModel>, JobError> {
        let model = SceneModel::decode(format, blob)?;
        Ok(Arc::new(model))
    }

    fn observe(&self, scene: &str, model: &RegionModel, metrics: &Metrics) {
        let Some(model) = model.downcast_ref::<SceneModel>() else {
            return;
        };
        let learner = &model.learner;
        for region in learner.leaves() {
            if let Some(r) = learner.reward(region) {
                metrics
                    .norm_error_l
                    .get_or_create(&RegionLabels {
                        scene: scene.to_owned(),
                        region: region.to_string(),
                    })
                    .set(r);
            }
        }
        if let Some(rate) = model.reanchor_rate() {
            metrics
                .reanchor_rate
                .get_or_create(&SceneLabels {
                    scene: scene.to_owned(),
                })
                .set(rate);
        }
    }
}
