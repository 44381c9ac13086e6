//! The learner as the service's training job (DESIGN §1 and §5): one [`Learner`] per scene,
//! fed the scene's trials in arrival order, its stale machines re-extracted after each batch,
//! persisted and published as an immutable [`SceneModel`].
//!
//! Why one learner per scene and not per region: a trial can make its region split
//! (criterion Γ), and the children inherit the parent's quantizers, so the region tree and the
//! regions' models change together. The queue is therefore kept per scene (under the root
//! region's id) and a job learns a batch of the scene's trials; what runs per region is the
//! expensive part — only the regions a batch touched get their machines re-extracted, on a
//! pool of threads sized to the cores (`training.threads`), and the batch's trials are
//! validated in parallel the same way.
//!
//! Storage (DESIGN §9): the trials table is the only copy of the trials. A scene's model is
//! one *head* row (region [`RegionKey::HEAD`]: parameters, scaling, region tree, bounded
//! histories, validation series) and one row per region (quantizers, machines, reward history,
//! the keys of the trials it learns from), each versioned with the run that wrote it. A batch
//! writes the head and the rows of the regions it changed, in the transaction that closes its
//! queue rows; a model is the head plus, per region, the newest row up to the head's version.
//! A region in which the batch changed only the history (trials routed there that its full
//! reservoir rejected: the count, the reward history, the prequential errors) gets a history
//! row instead ([`HISTORY_FORMAT`], a few kilobytes), which overrides the region row's history
//! when it is the newer of the two.
//! A job starts from the published model (a cheap clone: regions are shared handles, and one
//! is copied only when the batch changes it), reads from the store the trials of the regions
//! it touches, and drops them again before publishing, so memory holds models, not trials.
//! Likewise a published model keeps no training state (RobustGNG's per-node error histories and
//! window means, [`Learner::strip_training`]): most of a quantizer's memory, needed only to
//! train on. A job reads a region's state back from the region's stored row, the one of the
//! version it serves, before it learns a trial there.
//!
//! Prequential validation: every arriving trial is predicted by the published model *before*
//! it is learnt (one-step and long-term, against persistence), which gives the validation error
//! over time that the dashboard draws without holding out trials the robot paid for. The model
//! is the one serving when the batch started: mid-batch, the learner's machines are stale.
//!
//! Persistence: MessagePack (`rmp-serde`, named fields) rather than JSON, the models' float
//! arrays as byte strings (`io::packed`: f64 exact, NaN included; `io::packed32` for the local
//! maps' per-event arrays, which the maps keep in f32).
use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::references::{RECENT_TRIALS, RecentReferences};
use super::{
    JobError, JobInput, JobOutput, ModelLoader, Models, StoreReader, StoredModel, TrainedModel,
    TrainingJob,
};
use crate::learning::evaluate::{EvalOptions, References, evaluate_with};
use crate::learning::learner::Learner;
use crate::learning::model::{LearnerHead, RegionHistory, RegionModel, TrialKey, compact};
use crate::learning::params::LearnerParams;
use crate::metrics::{Metrics, RegionLabels, SceneLabels};
use crate::parallel::map_pulled;
use crate::quantize::RobustGng;
use crate::sim::{ActionSpace, ObjectKind, SceneConfig};
use crate::store::{ModelArtifact, QueueReason, RegionKey, SceneId, SceneRow};
use crate::trial::{Pose, Trial};

/// The `format` of a scene's head row.
pub const HEAD_FORMAT: &str = "pushlearn-scene-v2+msgpack";
/// The `format` of a region row.
pub const REGION_FORMAT: &str = "pushlearn-region-v2+msgpack";
/// The `format` of a region's history row ([`RegionHistory`]), written when a batch changed
/// only that of the region (trials its full reservoir rejected); it overrides the history in
/// the region row when it is newer.
pub const HISTORY_FORMAT: &str = "pushlearn-region-history-v1+msgpack";
/// The single-row format of earlier versions (the whole learner, every trial's features
/// included): refused at load time, so its scene is relearnt from the stored trials.
pub const LEGACY_FORMAT: &str = "pushlearn-learner-v1+msgpack";

/// Validation points the re-anchoring rate is averaged over.
const REANCHOR_WINDOW: usize = 20;
/// Reference motor commands a region's share of the action space is measured on.
const REFERENCE_MOTORS: usize = 4096;
/// Trials a rebuild reads from the store at a time.
const REBUILD_PAGE: i64 = 200;
/// Regions whose trials are read back at a time to re-extract their machines.
const EXTRACT_CHUNK: usize = 64;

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
    /// Constant velocity's one-step NRMSE (b(t) ⊕ o(t−1)).
    #[serde(default)]
    pub velocity_step: Option<f64>,
    /// The k-NN one-step and the nearest-action long-term references, fitted on the scene's
    /// newest trials before this one ([`RecentReferences`]); none before there are enough.
    #[serde(default)]
    pub knn_step: Option<f64>,
    #[serde(default)]
    pub nearest_action_long: Option<f64>,
}

/// What the service publishes for a scene.
#[derive(Clone, Debug)]
pub struct SceneModel {
    pub learner: Learner,
    /// Compacted past the learner's `history_cap`.
    pub validation: Vec<ValidationPoint>,
    /// The stored version of each region's row.
    pub region_versions: BTreeMap<usize, i64>,
    /// The yardsticks validation is compared with (not stored).
    pub references: RecentReferences,
}

/// The head row.
#[derive(Serialize, Deserialize)]
struct HeadRow {
    learner: LearnerHead,
    validation: Vec<ValidationPoint>,
}

impl SceneModel {
    pub fn new(params: LearnerParams) -> SceneModel {
        SceneModel {
            learner: Learner::new(params),
            validation: Vec::new(),
            region_versions: BTreeMap::new(),
            references: RecentReferences::default(),
        }
    }

    /// The head row's bytes.
    pub fn encode_head(&self) -> Result<Vec<u8>, rmp_serde::encode::Error> {
        rmp_serde::to_vec_named(&HeadRow {
            learner: self.learner.head(),
            validation: self.validation.clone(),
        })
    }

    /// One region row's bytes.
    pub fn encode_region(&self, region: usize) -> Result<Vec<u8>, rmp_serde::encode::Error> {
        let model = self
            .learner
            .region(region)
            .cloned()
            .unwrap_or_else(RegionModel::default);
        rmp_serde::to_vec_named(&model)
    }

    /// One region's history row bytes.
    pub fn encode_history(&self, region: usize) -> Result<Vec<u8>, rmp_serde::encode::Error> {
        let history = self
            .learner
            .region(region)
            .map(RegionModel::history)
            .unwrap_or_default();
        rmp_serde::to_vec_named(&history)
    }

    /// The published model of a scene, if any.
    pub fn of(models: &Models, scene_id: SceneId) -> Option<&SceneModel> {
        models.scene(scene_id).map(|s| s.model.as_ref())
    }

    /// The errors of this model's predictions of `trial`, if it can predict it, and of the
    /// references (fitted on the trials before it) on the same steps.
    fn validation_point(
        &self,
        trial: &Trial,
        references: Option<&References>,
    ) -> Option<ValidationPoint> {
        let ev = evaluate_with(
            &self.learner,
            std::slice::from_ref(trial),
            &EvalOptions {
                references,
                ..EvalOptions::default()
            },
        )
        .ok()?;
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
            velocity_step: Some(ev.velocity_step.nrmse()),
            knn_step: references.map(|_| ev.knn_step.nrmse()),
            nearest_action_long: references.map(|_| ev.nearest_action_long.nrmse()),
        })
    }

    /// Mean re-anchoring rate over the latest validation points.
    pub fn reanchor_rate(&self) -> Option<f64> {
        let recent = &self.validation[self.validation.len().saturating_sub(REANCHOR_WINDOW)..];
        (!recent.is_empty())
            .then(|| recent.iter().map(|v| v.reanchor_rate).sum::<f64>() / recent.len() as f64)
    }
}

/// A scene's model read back row by row: each region row is decoded and stripped of its
/// training state as it arrives, so loading holds one page of rows, not all of them.
#[derive(Default)]
struct SceneLoader {
    head: Option<HeadRow>,
    regions: Vec<(usize, Arc<RegionModel>)>,
    region_versions: BTreeMap<usize, i64>,
    /// History rows (they come first in key order), by region, with their versions.
    histories: BTreeMap<usize, (i64, RegionHistory)>,
    reference_motors: Option<Vec<Pose>>,
}

impl ModelLoader for SceneLoader {
    fn add(&mut self, rows: &[StoredModel]) -> Result<(), JobError> {
        for r in rows {
            if let Some(id) = r.region.history_region() {
                if r.format != HISTORY_FORMAT {
                    return Err(format!(
                        "history row format {:?} is not {HISTORY_FORMAT:?}",
                        r.format
                    )
                    .into());
                }
                self.histories
                    .insert(id, (r.version, rmp_serde::from_slice(&r.blob)?));
                continue;
            }
            if r.region == RegionKey::HEAD {
                if r.format != HEAD_FORMAT {
                    return Err(
                        format!("model format {:?} is not {HEAD_FORMAT:?}", r.format).into(),
                    );
                }
                self.head = Some(rmp_serde::from_slice(&r.blob)?);
                continue;
            }
            let head = self
                .head
                .as_ref()
                .ok_or("the scene's model has no head row")?;
            if r.format != REGION_FORMAT {
                return Err(
                    format!("region row format {:?} is not {REGION_FORMAT:?}", r.format).into(),
                );
            }
            let id = r.region.region().ok_or("negative region id")?;
            if id >= head.learner.tree.len() {
                continue;
            }
            let mut model: RegionModel = rmp_serde::from_slice(&r.blob)?;
            model.strip_training();
            self.regions.push((id, Arc::new(model)));
            self.region_versions.insert(id, r.version);
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<Arc<SceneModel>, JobError> {
        let head = self.head.ok_or("the scene's model has no head row")?;
        for (id, model) in &mut self.regions {
            if let Some((version, history)) = self.histories.remove(id)
                && version > self.region_versions[id]
            {
                Arc::make_mut(model).set_history(history);
            }
        }
        let mut learner = Learner::from_parts(head.learner, self.regions);
        if let Some(refs) = self.reference_motors {
            learner.set_reference_motors(refs);
        }
        Ok(Arc::new(SceneModel {
            learner,
            validation: head.validation,
            region_versions: self.region_versions,
            references: RecentReferences::default(),
        }))
    }
}

/// Motor commands spread over a scene's action space, if its object is one the simulator
/// knows (other scenes bound their tree by `max_leaves` only).
pub fn reference_motors(scene: &SceneRow) -> Option<Vec<Pose>> {
    let kind: ObjectKind = scene.object_kind.parse().ok()?;
    let cfg = match scene.settings.get("scene") {
        Some(v) => serde_json::from_value::<SceneConfig>(v.clone()).ok()?,
        None => SceneConfig::default(),
    };
    Some(ActionSpace::new(kind, &cfg).reference_motors(REFERENCE_MOTORS))
}

/// Reads back the stored trials `learner` needs for `keys`.
fn load_resident(
    learner: &mut Learner,
    source: &dyn StoreReader,
    keys: &[TrialKey],
) -> Result<(), JobError> {
    if keys.is_empty() {
        return Ok(());
    }
    let ids: Vec<i64> = keys.iter().map(|&k| k as i64).collect();
    for t in source.by_ids(&ids)? {
        learner.add_resident(t.id as u64, &t.trial);
    }
    Ok(())
}

/// Gives `region` of `model` its training state back from the region's stored row (the version
/// `model` serves).
fn restore_training(
    model: &mut SceneModel,
    source: &dyn StoreReader,
    region: usize,
) -> Result<(), JobError> {
    let version = *model.region_versions.get(&region).ok_or_else(|| {
        format!("region {region} has no stored row to read its training state from")
    })?;
    let row = source
        .region_row(region, version)?
        .ok_or_else(|| format!("region {region}'s row of version {version} is not stored"))?;
    if row.format != REGION_FORMAT {
        return Err(format!(
            "region row format {:?} is not {REGION_FORMAT:?}",
            row.format
        )
        .into());
    }
    // Only the quantizers are decoded: the row's maps and machines are skipped.
    #[derive(Deserialize)]
    struct Quantizers {
        input_quantizer: Option<RobustGng>,
        output_quantizer: Option<RobustGng>,
    }
    let stored: Quantizers = rmp_serde::from_slice(&row.blob)?;
    model
        .learner
        .restore_training(region, stored.input_quantizer, stored.output_quantizer)
        .map_err(|e| format!("region {region}, row version {version}: {e}"))?;
    Ok(())
}

/// The learner's training job.
pub struct LearnerJob {
    /// Parameters of a scene whose settings name none.
    pub params: LearnerParams,
    /// Threads a run uses for per-region work (0: one per core).
    pub threads: usize,
}

impl LearnerJob {
    pub fn new(params: LearnerParams) -> LearnerJob {
        LearnerJob { params, threads: 0 }
    }

    fn threads(&self) -> usize {
        if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }

    /// The scene's learner parameters: its `settings.learner` object (any subset of
    /// `LearnerParams`'s fields) over the job's defaults.
    pub fn params_for(&self, scene: &SceneRow) -> Result<LearnerParams, JobError> {
        self.learner_params(&scene.settings)
            .map_err(|e| format!("scene {:?}: {e}", scene.name).into())
    }

    /// The learner parameters a scene's `settings` give, checked
    /// ([`LearnerParams::validate`]).
    fn learner_params(&self, settings: &serde_json::Value) -> Result<LearnerParams, String> {
        let Some(overrides) = settings.get("learner") else {
            return Ok(self.params.clone());
        };
        let mut base = serde_json::to_value(&self.params).map_err(|e| e.to_string())?;
        merge(&mut base, overrides);
        let params: LearnerParams =
            serde_json::from_value(base).map_err(|e| format!("settings.learner: {e}"))?;
        params
            .validate()
            .map_err(|e| format!("settings.learner.{e}"))?;
        Ok(params)
    }

    /// Re-extracts the machines of every stale leaf, reading their trials back in chunks.
    fn rebuild(&self, learner: &mut Learner, source: &dyn StoreReader) -> Result<usize, JobError> {
        let stale = learner.stale_regions();
        for chunk in stale.chunks(EXTRACT_CHUNK) {
            let missing: Vec<TrialKey> =
                chunk.iter().flat_map(|&r| learner.missing_of(r)).collect();
            let loaded = !missing.is_empty();
            load_resident(learner, source, &missing)?;
            learner.rebuild_parallel(chunk, self.threads())?;
            if loaded {
                learner.drop_resident();
            }
        }
        Ok(stale.len())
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
    fn check_settings(&self, settings: &serde_json::Value) -> Result<(), String> {
        self.learner_params(settings).map(drop)
    }

    fn run(&self, input: JobInput) -> Result<JobOutput, JobError> {
        let rebuild = input.items.iter().any(|i| i.reason == QueueReason::Rebuild);
        let retrain = input.items.iter().any(|i| i.reason == QueueReason::Retrain);
        let published = SceneModel::of(&input.current, input.scene.id).filter(|_| !rebuild);
        let mut model = match published {
            Some(m) => m.clone(),
            None => SceneModel::new(self.params_for(&input.scene)?),
        };
        if !model.learner.has_reference_motors()
            && let Some(refs) = reference_motors(&input.scene)
        {
            model.learner.set_reference_motors(refs);
        }
        let source = input.source.as_ref();
        let clock = std::time::Instant::now();
        // Validated against the model the service was serving when the trials arrived, not
        // the one half-way through this batch (whose machines are stale).
        // After a start the yardsticks are refilled from the trials stored before this batch.
        if model.references.is_empty()
            && model.learner.trials_learnt() > 0
            && let (Some(first), Some(scaling)) = (input.trials.first(), model.learner.scaling())
        {
            let recent = source.before(first.id, RECENT_TRIALS as i64)?;
            model
                .references
                .extend(recent.into_iter().map(|t| t.trial), scaling);
        }
        if let Some(p) = published {
            let references = model.references.fitted();
            let trials: Vec<&Trial> = input.trials.iter().map(|t| &t.trial).collect();
            let points = map_pulled(trials, self.threads(), |t| {
                p.validation_point(t, references)
            });
            model.validation.extend(points.into_iter().flatten());
            compact(&mut model.validation, model.learner.params().history_cap);
        }
        let validate_s = clock.elapsed().as_secs_f64();
        let mut refused = Vec::new();
        let mut count = 0;
        let threads = self.threads();
        // The quantizer fits of a batch's trials run side by side, up to the next trial that
        // needs one of them ([`Learner::learn_deferred`]); a region's own fits stay in order.
        let mut learn = |model: &mut SceneModel, trials: Vec<crate::store::StoredTrial>| {
            for stored in trials {
                count += 1;
                let missing = model.learner.missing_trials(&stored.trial.motor_command);
                load_resident(&mut model.learner, source, &missing)?;
                if let Some(region) = model.learner.cold_region(&stored.trial.motor_command) {
                    restore_training(model, source, region)?;
                }
                // Trials were validated on arrival; one the learner still refuses (its limits
                // are configurable separately) is reported, not retried forever.
                if let Err(e) =
                    model
                        .learner
                        .learn_deferred(stored.id as u64, stored.trial, threads)
                {
                    use crate::learning::learner::LearnError;
                    if matches!(
                        e,
                        LearnError::NotResident(_) | LearnError::NoTrainingState { .. }
                    ) {
                        return Err(JobError::from(e));
                    }
                    refused.push(format!("trial {}: {e}", stored.id));
                }
            }
            // A fit that fails is reported like a refused trial, as when it ran in line.
            if let Err(e) = model.learner.fit_deferred(threads) {
                refused.push(format!("a quantizer fit: {e}"));
            }
            Ok::<(), JobError>(())
        };
        if rebuild {
            let mut after = 0;
            loop {
                let page = source.queued_page(after, REBUILD_PAGE)?;
                let Some(last) = page.last() else { break };
                after = last.id;
                learn(&mut model, page)?;
                // Bound memory: the trials of the regions learnt so far are read back when
                // a region is touched again.
                model.learner.drop_resident();
            }
            model.references = RecentReferences::default();
        } else {
            let arrived: Vec<Trial> = input.trials.iter().map(|t| t.trial.clone()).collect();
            learn(&mut model, input.trials)?;
            if let Some(scaling) = model.learner.scaling().cloned() {
                model.references.extend(arrived, &scaling);
            }
        }
        if retrain {
            model.learner.mark_all_stale();
        }
        let learn_s = clock.elapsed().as_secs_f64() - validate_s;
        let rebuilt = self.rebuild(&mut model.learner, source)?;
        let extract_s = clock.elapsed().as_secs_f64() - validate_s - learn_s;
        model.learner.drop_resident();
        let changes = model.learner.take_changed();
        let mut rows = Vec::with_capacity(changes.regions.len() + changes.histories.len() + 1);
        let mut bytes = 0;
        let mut push = |region: RegionKey, format: &str, blob: Vec<u8>| {
            bytes += blob.len();
            rows.push(ModelArtifact {
                region,
                version: input.next_version,
                format: format.to_owned(),
                blob,
            });
        };
        for &region in &changes.histories {
            push(
                RegionKey::history_of(region),
                HISTORY_FORMAT,
                model.encode_history(region)?,
            );
        }
        for &region in &changes.regions {
            push(
                RegionKey::from(region),
                REGION_FORMAT,
                model.encode_region(region)?,
            );
            model.region_versions.insert(region, input.next_version);
        }
        push(RegionKey::HEAD, HEAD_FORMAT, model.encode_head()?);
        // The rows hold the full state; the published model only what predictions need.
        model.learner.strip_training();
        let encode_s = clock.elapsed().as_secs_f64() - validate_s - learn_s - extract_s;
        let mut message = format!(
            "{} trial(s) learnt{}, {} region(s) re-extracted, {} region row(s) and {} history \
             row(s) written, {} trials in the learner, {} bytes; seconds: validate \
             {validate_s:.3}, learn {learn_s:.3}, extract {extract_s:.3}, encode {encode_s:.3}",
            count - refused.len(),
            if rebuild { " from scratch" } else { "" },
            rebuilt,
            changes.regions.len(),
            changes.histories.len(),
            model.learner.trials_learnt(),
            bytes
        );
        if !refused.is_empty() {
            message.push_str("; refused: ");
            message.push_str(&refused.join("; "));
        }
        Ok(JobOutput {
            model: Some(TrainedModel {
                rows,
                replace_all: rebuild,
                live: Arc::new(model),
            }),
            message: Some(message),
        })
    }

    fn loader(&self, scene: &SceneRow) -> Result<Box<dyn ModelLoader>, JobError> {
        Ok(Box::new(SceneLoader {
            reference_motors: reference_motors(scene),
            ..SceneLoader::default()
        }))
    }

    fn observe(&self, scene: &str, model: &SceneModel, metrics: &Metrics) {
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
