//! `GET /v1/scenes/{scene}/metrics/history` (DESIGN §8): the learning history the dashboard
//! draws (thesis Figs. 35–37), from the published snapshot and the store's run log.
//!
//! Readings:
//! - `actions` are the learnt trials, in learning order, each with the *current* leaf its motor
//!   command falls in: the action-frequency plots of the thesis are drawn per final region the
//!   same way.
//! - The learner keeps its histories compacted (newest entries dense, older ones thinned), and
//!   this endpoint downsamples each series to at most `?points=` entries (default
//!   [`HISTORY_POINTS`], at most [`HISTORY_CAP`]), evenly over the series and always keeping its
//!   newest entry; the normErrorL series are drawn for the leaves only (an inner region's series
//!   is the first part of its children's) and share a budget of four times `points`. A poll
//!   stays small at any age.
use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, ApiQuery};
use super::predict::published;
use super::scenes::find_scene;
use crate::store::RunOutcome;

/// The learning history.
pub fn routes() -> Router<AppState> {
    Router::new().route("/v1/scenes/{scene}/metrics/history", get(history))
}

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

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RewardSeries {
    pub region: usize,
    /// [trials learnt, normErrorL] pairs.
    pub points: Vec<[f64; 2]>,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct ActionPoint {
    /// Position of the trial in learning order (1-based).
    pub trial: usize,
    /// The current leaf its motor command falls in.
    pub region: usize,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct ValidationView {
    /// Trials learnt before this one was predicted.
    pub trial: usize,
    pub nrmse_step: f64,
    pub persistence_step: f64,
    pub nrmse_long: f64,
    pub persistence_long: f64,
    /// Constant velocity's one-step NRMSE.
    pub velocity_step: Option<f64>,
    /// The k-NN (k = 10) one-step reference, fitted on the scene's newest 500 trials before
    /// this one (a yardstick; the service predicts with its machines).
    pub knn_step: Option<f64>,
    /// The nearest-action long-term reference (the trajectory of the trial with the nearest
    /// finger start and motor command), fitted likewise.
    pub nearest_action_long: Option<f64>,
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
                region: id,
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
                region: learner.tree().route(m),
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
                velocity_step: v.velocity_step,
                knn_step: v.knn_step,
                nearest_action_long: v.nearest_action_long,
            })
            .collect();
    }
    Ok(Json(out))
}
