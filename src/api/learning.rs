//! The learner's other endpoints (DESIGN §8): the next push (`actions/next`, thesis
//! Algorithm 3 line 2), the region tree, a region's machine, the learning history the
//! dashboard draws (Figs. 35–37), and retraining on request.
//!
//! Everything but `retrain` reads the published snapshot only.
//!
//! Readings:
//! - `actions/next` before any model: a uniformly random action, region 0, no reward.
//! - A scene's action space is the simulator's for its `object_kind` (`polyflap`, `box`),
//!   shaped by `settings.scene` (a `SceneConfig` subset) if given; other kinds get 422
//!   `no_action_space` (their robot chooses its own pushes, the rest of the API still works).
//! - The history's `actions` are the learnt trials, in learning order, each with the *current*
//!   leaf its motor command falls in: the action-frequency plots of the thesis are drawn per
//!   final region the same way.
//! - The learner keeps its histories compacted (newest entries dense, older ones thinned), and
//!   `metrics/history` downsamples each series to at most `?points=` entries (default
//!   [`HISTORY_POINTS`], at most [`HISTORY_CAP`]), evenly over the series and always keeping its
//!   newest entry; the normErrorL series are drawn for the leaves only (an inner region's series
//!   is the first part of its children's) and share a budget of four times `points`. A poll
//!   stays small at any age.
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, ApiQuery, OptionalJson};
use super::predict::published;
use super::scenes::find_scene;
use crate::learning::policy::{self, Mode};
use crate::sim::{ActionSpace, ObjectKind, SceneConfig};
use crate::ssm::Machine;
use crate::store::{QueueReason, RunOutcome, SceneRow};
use crate::training::ROOT_REGION;
use crate::trial::{Action, Pose};

/// Largest `points` a history request may ask for.
pub const HISTORY_CAP: usize = 5000;
/// Entries per history series by default.
pub const HISTORY_POINTS: usize = 500;

#[derive(Clone, Copy, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct HistoryQuery {
    /// Entries per series at most (default 500, at most 5000).
    pub points: Option<usize>,
}

#[derive(Clone, Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NextActionRequest {
    /// Probability of a random action (default: the learner's, 0.3); 1 is online learning.
    pub epsilon: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct NextAction {
    #[schema(value_type = super::schemas::ActionDoc)]
    pub action: Action,
    /// The finger's target pose for the action.
    #[schema(value_type = Vec<f64>)]
    pub motor_command: Pose,
    pub region: i64,
    /// `random` (exploration, probability ε) or `greedy` (the most rewarding region).
    #[schema(value_type = String)]
    pub mode: Mode,
    /// The chosen region's reward (learning progress, or normErrorL), if it has one.
    pub reward: Option<f64>,
    pub model_version: i64,
}

/// The action space of a scene, if its object is one the simulator knows.
pub fn action_space(scene: &SceneRow) -> Result<ActionSpace, ApiError> {
    let refuse = ApiError::NoActionSpace;
    let kind: ObjectKind = scene
        .object_kind
        .parse()
        .map_err(|e: String| refuse(format!("scene {:?}: {e}", scene.name)))?;
    let cfg = match scene.settings.get("scene") {
        Some(v) => serde_json::from_value::<SceneConfig>(v.clone())
            .map_err(|e| refuse(format!("scene {:?}: settings.scene: {e}", scene.name)))?,
        None => SceneConfig::default(),
    };
    Ok(ActionSpace::new(kind, &cfg))
}

/// Next action, regions and machines, history and retraining, under `/v1/scenes/{scene}/`.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/v1/scenes/{scene}/actions/next", post(next_action))
        .route("/v1/scenes/{scene}/regions", get(regions))
        .route("/v1/scenes/{scene}/regions/{id}/machine", get(machine))
        .route("/v1/scenes/{scene}/metrics/history", get(history))
        .route("/v1/scenes/{scene}/retrain", post(retrain))
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/actions/next", tag = "learning",
    request_body(content = Option<NextActionRequest>, description = "Optional; `{}` or no body for the defaults"),
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "The next push to perform", body = NextAction),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 422, description = "Bad epsilon, or no action space for the scene's object", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn next_action(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    OptionalJson(body): OptionalJson<NextActionRequest>,
) -> Result<Json<NextAction>, ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let space = action_space(&scene)?;
    let models = state.models.load();
    let model = published(&models, scene.id).ok();
    let learner = model.map(|(m, _)| &m.learner);
    let defaults = learner.map(|l| l.params().policy).unwrap_or_default();
    let epsilon = body.epsilon.unwrap_or(defaults.epsilon);
    if !(0.0..=1.0).contains(&epsilon) {
        return Err(ApiError::invalid_field(
            "epsilon",
            "epsilon must be between 0 and 1",
        ));
    }
    let mut rng = rand::rng();
    let candidates: Vec<Action> = (0..defaults.candidates.max(1))
        .map(|_| space.sample(&mut rng))
        .collect();
    let motors: Vec<Pose> = candidates.iter().map(|a| space.motor_command(a)).collect();
    let regions = match learner {
        Some(l) => l.route_all(&motors),
        None => vec![0; motors.len()],
    };
    let choice = policy::choose(
        &regions,
        |r| learner.and_then(|l| l.reward(r)),
        epsilon,
        &mut rng,
    )
    .ok_or_else(|| ApiError::internal("no candidate actions"))?;
    Ok(Json(NextAction {
        action: candidates[choice.candidate],
        motor_command: motors[choice.candidate],
        region: choice.region as i64,
        mode: choice.mode,
        reward: choice.reward,
        model_version: model.map_or(0, |(_, v)| v),
    }))
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct SplitView {
    /// The motor-command component cut.
    pub dim: usize,
    pub threshold: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RegionView {
    pub id: i64,
    pub parent: Option<i64>,
    /// Lower then upper child; empty for a leaf.
    pub children: Vec<i64>,
    pub leaf: bool,
    pub depth: usize,
    /// Trials the region holds (a split region keeps those it had).
    pub trials: usize,
    pub split: Option<SplitView>,
    pub input_nodes: usize,
    pub output_nodes: usize,
    /// States of the trajectory and the concept machine.
    pub states: usize,
    pub concept_states: usize,
    pub norm_error_l: Option<f64>,
    /// Bumped each time the region's machines are re-extracted.
    pub machine_version: u64,
    /// The machines lag the quantizers (re-extraction pending).
    pub stale: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RegionList {
    pub model_version: i64,
    pub trials_learnt: usize,
    /// Every region, parents before children.
    pub regions: Vec<RegionView>,
}

#[utoipa::path(get, path = "/v1/scenes/{scene}/regions", tag = "learning",
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 200, description = "The region tree (empty before the first model)", body = RegionList),
        (status = 404, description = "Unknown scene", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn regions(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
) -> Result<Json<RegionList>, ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let models = state.models.load();
    let Ok((model, version)) = published(&models, scene.id) else {
        return Ok(Json(RegionList {
            model_version: 0,
            trials_learnt: 0,
            regions: Vec::new(),
        }));
    };
    let learner = &model.learner;
    let states = |m: &Option<Machine>| m.as_ref().map_or(0, |m| m.ssm().n_states());
    let regions = learner
        .tree()
        .regions()
        .iter()
        .map(|r| {
            let m = learner.region(r.id);
            RegionView {
                id: r.id as i64,
                parent: r.parent.map(|p| p as i64),
                children: r
                    .split
                    .map(|(_, c)| c.iter().map(|&c| c as i64).collect())
                    .unwrap_or_default(),
                leaf: r.is_leaf(),
                depth: r.depth,
                trials: m.map_or(0, |m| m.trial_count),
                split: r.split.map(|(s, _)| SplitView {
                    dim: s.component,
                    threshold: s.value,
                }),
                input_nodes: m
                    .and_then(|m| m.input_quantizer.as_ref())
                    .map_or(0, |q| q.len()),
                output_nodes: m
                    .and_then(|m| m.output_quantizer.as_ref())
                    .map_or(0, |q| q.len()),
                states: m.map_or(0, |m| states(&m.trajectory)),
                concept_states: m.map_or(0, |m| states(&m.concept)),
                norm_error_l: m.and_then(|m| m.reward()),
                machine_version: m.map_or(0, |m| m.version),
                stale: m.is_some_and(|m| m.stale),
            }
        })
        .collect();
    Ok(Json(RegionList {
        model_version: version,
        trials_learnt: learner.trials_learnt(),
        regions,
    }))
}

#[derive(Clone, Copy, Debug, Default, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum MachineFormat {
    #[default]
    Json,
    Dot,
}

#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum MachineKind {
    /// Inputs × output-quantizer symbols: predicts the object's motion.
    #[default]
    Trajectory,
    /// Inputs × 15 concept symbols (behaviour × motion).
    Concept,
}

#[derive(Clone, Copy, Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct MachineQuery {
    /// `json` (default) or `dot` (Graphviz).
    #[param(value_type = Option<String>)]
    pub format: Option<MachineFormat>,
    /// `trajectory` (default) or `concept`.
    #[param(value_type = Option<String>)]
    pub kind: Option<MachineKind>,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct TransitionView {
    pub from: usize,
    pub input: usize,
    pub output: usize,
    pub to: usize,
    /// p(to, output | from, input) (Eq. 25).
    pub p: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct MachineView {
    pub region: i64,
    #[schema(value_type = String)]
    pub kind: MachineKind,
    pub states: usize,
    pub inputs: usize,
    pub outputs: usize,
    pub transitions: Vec<TransitionView>,
}

fn transitions(machine: &Machine) -> Vec<TransitionView> {
    let ssm = machine.ssm();
    let mut out = Vec::new();
    for q in 0..ssm.n_states() {
        for g in ssm.groups_of(q) {
            for e in ssm.edges_of(g) {
                out.push(TransitionView {
                    from: q,
                    input: g.x as usize,
                    output: e.y as usize,
                    to: e.next as usize,
                    p: e.p,
                });
            }
        }
    }
    out
}

#[utoipa::path(get, path = "/v1/scenes/{scene}/regions/{id}/machine", tag = "learning",
    params(
        ("scene" = String, Path, description = "Scene name"),
        ("id" = i64, Path, description = "Region id"),
        MachineQuery,
    ),
    responses(
        (status = 200, description = "The region's machine as JSON, or as DOT (text/vnd.graphviz)", body = MachineView),
        (status = 400, description = "Bad format or kind", body = ErrorBody),
        (status = 404, description = "Unknown scene or region", body = ErrorBody),
        (status = 503, description = "The region has no machine yet", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn machine(
    State(state): State<AppState>,
    ApiPath((scene, id)): ApiPath<(String, i64)>,
    ApiQuery(query): ApiQuery<MachineQuery>,
) -> Result<Response, ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let models = state.models.load();
    let (model, _) = published(&models, scene.id)?;
    let unknown = || ApiError::NotFound {
        message: format!("no region {id}"),
        field: Some("id".into()),
    };
    let region = usize::try_from(id).map_err(|_| unknown())?;
    let r = model.learner.region(region).ok_or_else(unknown)?;
    let kind = query.kind.unwrap_or_default();
    let machine = match kind {
        MachineKind::Trajectory => r.trajectory.as_ref(),
        MachineKind::Concept => r.concept.as_ref(),
    }
    .ok_or_else(|| ApiError::NoModel(format!("region {id} has no machine yet")))?;
    Ok(match query.format.unwrap_or_default() {
        MachineFormat::Dot => (
            [(header::CONTENT_TYPE, "text/vnd.graphviz; charset=utf-8")],
            machine.to_dot(None, None, 0.0),
        )
            .into_response(),
        MachineFormat::Json => {
            let ssm = machine.ssm();
            Json(MachineView {
                region: id,
                kind,
                states: ssm.n_states(),
                inputs: ssm.n_inputs(),
                outputs: ssm.n_outputs(),
                transitions: transitions(machine),
            })
            .into_response()
        }
    })
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RewardSeries {
    pub region: i64,
    /// [trials learnt, normErrorL] pairs.
    pub points: Vec<[f64; 2]>,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct ActionPoint {
    /// Position of the trial in learning order (1-based).
    pub trial: usize,
    /// The current leaf its motor command falls in.
    pub region: i64,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct ValidationView {
    /// Trials learnt before this one was predicted.
    pub trial: usize,
    pub nrmse_step: f64,
    pub persistence_step: f64,
    pub nrmse_long: f64,
    pub persistence_long: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RunView {
    pub finished_ms: i64,
    pub seconds: f64,
    pub items: i64,
    /// `ok` or `failed`.
    #[schema(value_type = String)]
    pub outcome: RunOutcome,
    pub model_version: Option<i64>,
    pub message: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct History {
    pub model_version: i64,
    pub trials_learnt: usize,
    pub queue_pending: i64,
    pub norm_error_l: Vec<RewardSeries>,
    pub actions: Vec<ActionPoint>,
    /// Prequential: each trial predicted by the model before it was learnt.
    pub validation: Vec<ValidationView>,
    /// The latest training runs, newest first.
    pub training_runs: Vec<RunView>,
}

/// At most `n` entries of `v`, evenly spread, the first and the last kept.
fn downsample<T: Clone>(v: &[T], n: usize) -> Vec<T> {
    if v.len() <= n {
        return v.to_vec();
    }
    if n <= 1 {
        return v.last().cloned().into_iter().collect();
    }
    let last = v.len() - 1;
    (0..n).map(|i| v[i * last / (n - 1)].clone()).collect()
}

#[utoipa::path(get, path = "/v1/scenes/{scene}/metrics/history", tag = "learning",
    params(("scene" = String, Path, description = "Scene name"), HistoryQuery),
    responses(
        (status = 200, description = "normErrorL, action and validation histories, training runs", body = History),
        (status = 404, description = "Unknown scene", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn history(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    ApiQuery(query): ApiQuery<HistoryQuery>,
) -> Result<Json<History>, ApiError> {
    let points = query.points.unwrap_or(HISTORY_POINTS).clamp(2, HISTORY_CAP);
    let scene = find_scene(&state, &scene).await?;
    let queue_pending = state.store.scene_queue_depth(scene.id).await?;
    let training_runs = state
        .store
        .training_runs(scene.id, 50)
        .await?
        .into_iter()
        .map(|r| RunView {
            finished_ms: r.finished_ms,
            seconds: (r.finished_ms - r.started_ms) as f64 / 1000.0,
            items: r.items,
            outcome: r.outcome,
            model_version: r.model_version,
            message: r.message,
        })
        .collect();
    let models = state.models.load();
    let mut out = History {
        model_version: 0,
        trials_learnt: 0,
        queue_pending,
        norm_error_l: Vec::new(),
        actions: Vec::new(),
        validation: Vec::new(),
        training_runs,
    };
    if let Ok((model, version)) = published(&models, scene.id) {
        let learner = &model.learner;
        out.model_version = version;
        out.trials_learnt = learner.trials_learnt();
        let leaves = learner.leaves();
        let per_region = (4 * points / leaves.len().max(1)).clamp(8, points);
        out.norm_error_l = leaves
            .iter()
            .filter_map(|&id| learner.region(id).map(|r| (id, r)))
            .filter(|(_, r)| !r.rewards.is_empty())
            .map(|(id, r)| RewardSeries {
                region: id as i64,
                points: downsample(&r.rewards, per_region)
                    .iter()
                    .map(|p| [p.iteration as f64, p.norm_error_l])
                    .collect(),
            })
            .collect();
        out.actions = downsample(learner.motor_log(), points)
            .iter()
            .map(|(trial, m)| ActionPoint {
                trial: *trial,
                region: learner.tree().route(m) as i64,
            })
            .collect();
        out.validation = downsample(&model.validation, points)
            .iter()
            .map(|v| ValidationView {
                trial: v.trial,
                nrmse_step: v.nrmse_step,
                persistence_step: v.persistence_step,
                nrmse_long: v.nrmse_long,
                persistence_long: v.persistence_long,
            })
            .collect();
    }
    Ok(Json(out))
}

#[derive(Clone, Copy, Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RetrainRequest {
    /// Relearn every stored trial from scratch instead of re-extracting the machines.
    pub from_scratch: Option<bool>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RetrainQueued {
    pub queued: bool,
    /// `retrain` (re-extract every region's machines) or `rebuild` (relearn from scratch).
    pub reason: String,
    pub queue_id: i64,
}

#[utoipa::path(post, path = "/v1/scenes/{scene}/retrain", tag = "learning",
    request_body(content = Option<RetrainRequest>, description = "Optional"),
    params(("scene" = String, Path, description = "Scene name")),
    responses(
        (status = 202, description = "Queued for the training worker", body = RetrainQueued),
        (status = 404, description = "Unknown scene", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn retrain(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    OptionalJson(body): OptionalJson<RetrainRequest>,
) -> Result<(StatusCode, Json<RetrainQueued>), ApiError> {
    let scene = find_scene(&state, &scene).await?;
    let reason = if body.from_scratch.unwrap_or(false) {
        QueueReason::Rebuild
    } else {
        QueueReason::Retrain
    };
    let queue_id = state.store.enqueue(scene.id, ROOT_REGION, reason).await?;
    state.queue.notify_one();
    Ok((
        StatusCode::ACCEPTED,
        Json(RetrainQueued {
            queued: true,
            reason: reason.as_str().to_owned(),
            queue_id,
        }),
    ))
}
