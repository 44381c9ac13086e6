//! `GET /v1/scenes/{scene}/metrics/action-map`: the action space as a map for the dashboard
//! (issue 11): start pose × push angle, each cell with the leaf region its centre falls in
//! now, every leaf with its reward and prequential error now and over the trials learnt, and
//! the learnt trials as (position, start pose, angle), so that the page can colour the map by
//! reward, error or visits at any trial count. The thesis draws where active learning pushed
//! per region over time (Figs. 36–37); at hundreds of regions that is one line per region, a
//! map is what stays readable.
//!
//! Readings:
//! - A trial's action is recovered from its motor command m (the learner logs m only): the
//!   push angle from m's yaw (the finger points along its push, yaw = −angle), the start pose
//!   as the one whose motor command at that angle is nearest m. Trials posted with motor
//!   commands off the scene's grid land on the nearest start pose.
//! - The learner's motor log is compacted (newest entries dense, older ones thinned, each
//!   keeping its position in learning order); so is each region's history. The page weights a
//!   logged trial by the gap to the previous one, and reads a cell's reward and error at trial
//!   t from its current leaf's history (a leaf's history begins with its ancestors', as the
//!   normErrorL series do): the region that cell belonged to at t, as of its last trial.
//! - `reward` is what the greedy choice maximises (`reward_kind`): learning progress with its
//!   exploration term, or normErrorL; `error` is the mean of the region's last prequential
//!   one-step NRMSEs (each trial predicted before it was learnt). The history records the
//!   exploration term on the region's trials alone (UCB1's c·sqrt(ln N / n)): the share of the
//!   action space that the greedy choice also weighs is known only when it chooses.
//! - Scenes whose object the simulator does not know have no action space: 422
//!   `no_action_space`, as for `actions/next`. Before the first model: 200 with no cells.
use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::actions::action_space;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, ApiQuery};
use super::history::{HISTORY_CAP, HISTORY_POINTS};
use super::predict::published;
use super::scenes::find_scene;
use crate::learning::progress::RewardKind;
use crate::sim::ActionSpace;
use crate::trial::{Action, Pose};

/// Angle bins of the map by default; at most [`MAX_BINS`].
pub const DEFAULT_BINS: usize = 24;
pub const MAX_BINS: usize = 180;

#[derive(Clone, Copy, Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ActionMapQuery {
    /// Angle bins of the map (default 24, 1 to 180).
    pub bins: Option<usize>,
    /// Entries per history at most (default 500, at most 5000): the trials, and a budget of
    /// four times this shared by the leaves' histories.
    pub points: Option<usize>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct MapRegion {
    pub id: usize,
    /// Trials the region learnt.
    pub trials: usize,
    /// Its reward now (`None` before it has one).
    pub reward: Option<f64>,
    /// Mean of its last prequential one-step NRMSEs now.
    pub error: Option<f64>,
    /// [trials learnt, reward, error] at each of its (and its ancestors') trials, oldest first.
    #[schema(value_type = Vec<Vec<Option<f64>>>)]
    pub history: Vec<(usize, Option<f64>, Option<f64>)>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ActionMap {
    pub model_version: i64,
    pub trials_learnt: usize,
    /// `learning_progress` or `norm_error_l`: what `reward` is.
    pub reward_kind: String,
    pub start_poses: usize,
    pub angle_min_deg: f64,
    pub angle_max_deg: f64,
    pub angle_bins: usize,
    /// `cells[s][b]`: the leaf that the centre of start pose s, angle bin b falls in now
    /// (empty before the first model).
    pub cells: Vec<Vec<usize>>,
    /// The leaves.
    pub regions: Vec<MapRegion>,
    /// [position in learning order (1-based), start pose, angle (degrees)] of the logged
    /// trials, oldest first.
    #[schema(value_type = Vec<Vec<f64>>)]
    pub trials: Vec<(usize, usize, f64)>,
}

/// The action whose motor command is `m` (see the module's readings).
pub fn action_of(space: &ActionSpace, m: &Pose) -> Action {
    let (lo, hi) = space.angle_range_deg();
    let angle = -m[5].to_degrees();
    let angle_deg = if angle.is_finite() {
        angle.clamp(lo, hi)
    } else {
        lo
    };
    let distance = |start_pose: usize| {
        let c = space.motor_command(&Action {
            start_pose,
            angle_deg,
        });
        (0..3).map(|k| (c[k] - m[k]).powi(2)).sum::<f64>()
    };
    let start_pose = (0..space.start_poses())
        .min_by(|&a, &b| distance(a).total_cmp(&distance(b)))
        .unwrap_or(0);
    Action {
        start_pose,
        angle_deg,
    }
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

/// The action map.
pub fn routes() -> Router<AppState> {
    Router::new().route("/v1/scenes/{scene}/metrics/action-map", get(action_map))
}

#[utoipa::path(get, path = "/v1/scenes/{scene}/metrics/action-map", tag = "learning",
    params(("scene" = String, Path, description = "Scene name"), ActionMapQuery),
    responses(
        (status = 200, description = "The action space as a map: regions, rewards, errors and visits", body = ActionMap),
        (status = 404, description = "Unknown scene", body = ErrorBody),
        (status = 422, description = "Bad bins, or no action space for the scene's object", body = ErrorBody),
    ),
    security(("bearer" = [])))]
pub async fn action_map(
    State(state): State<AppState>,
    ApiPath(scene): ApiPath<String>,
    ApiQuery(query): ApiQuery<ActionMapQuery>,
) -> Result<Json<ActionMap>, ApiError> {
    let bins = query.bins.unwrap_or(DEFAULT_BINS);
    if !(1..=MAX_BINS).contains(&bins) {
        return Err(ApiError::invalid_field(
            "bins",
            format!("bins is {bins}, must be within 1..={MAX_BINS}"),
        ));
    }
    let points = query.points.unwrap_or(HISTORY_POINTS).clamp(2, HISTORY_CAP);
    let scene = find_scene(&state, &scene).await?;
    let space = action_space(&scene)?;
    let (lo, hi) = space.angle_range_deg();
    let mut out = ActionMap {
        model_version: 0,
        trials_learnt: 0,
        reward_kind: "learning_progress".into(),
        start_poses: space.start_poses(),
        angle_min_deg: lo,
        angle_max_deg: hi,
        angle_bins: bins,
        cells: Vec::new(),
        regions: Vec::new(),
        trials: Vec::new(),
    };
    let models = state.models.load();
    let Ok((model, version)) = published(&models, scene.id) else {
        return Ok(Json(out));
    };
    let learner = &model.learner;
    let kind = learner.params().policy.reward;
    out.model_version = version;
    out.trials_learnt = learner.trials_learnt();
    if kind == RewardKind::NormErrorL {
        out.reward_kind = "norm_error_l".into();
    }
    out.cells = (0..space.start_poses())
        .map(|start_pose| {
            (0..bins)
                .map(|b| {
                    let angle_deg = lo + (b as f64 + 0.5) / bins as f64 * (hi - lo);
                    let m = space.motor_command(&Action {
                        start_pose,
                        angle_deg,
                    });
                    learner.tree().route(&m)
                })
                .collect()
        })
        .collect();
    let leaves = learner.leaves();
    let per_region = (4 * points / leaves.len().max(1)).clamp(8, points);
    let finite = |v: f64| v.is_finite().then_some(v);
    out.regions = leaves
        .iter()
        .filter_map(|&id| learner.region(id).map(|r| (id, r)))
        .map(|(id, r)| MapRegion {
            id,
            trials: r.trial_count,
            reward: learner.reward(id).and_then(finite),
            error: (!r.errors.is_empty())
                .then(|| r.errors.iter().sum::<f64>() / r.errors.len() as f64)
                .and_then(finite),
            history: downsample(&r.rewards, per_region)
                .iter()
                .map(|p| {
                    let reward = match kind {
                        RewardKind::NormErrorL => Some(p.norm_error_l),
                        RewardKind::LearningProgress => p.progress,
                    };
                    (
                        p.iteration,
                        reward.and_then(finite),
                        p.error.and_then(finite),
                    )
                })
                .collect(),
        })
        .collect();
    out.trials = downsample(learner.motor_log(), points)
        .iter()
        .map(|(position, m)| {
            let a = action_of(&space, m);
            (*position, a.start_pose, a.angle_deg)
        })
        .collect();
    Ok(Json(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{ObjectKind, SceneConfig};
    use rand::SeedableRng;

    #[test]
    fn actions_are_recovered_from_their_motor_commands() {
        let space = ActionSpace::new(ObjectKind::Polyflap, &SceneConfig::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..500 {
            let a = space.sample(&mut rng);
            let b = action_of(&space, &space.motor_command(&a));
            assert_eq!(b.start_pose, a.start_pose, "{a:?} → {b:?}");
            assert!((b.angle_deg - a.angle_deg).abs() < 1e-9, "{a:?} → {b:?}");
        }
        // A motor command off the grid lands on the nearest start pose, angle clamped.
        let mut m = space.motor_command(&Action {
            start_pose: 4,
            angle_deg: 90.0,
        });
        m[0] += 1e-3;
        m[5] = 0.0;
        let (lo, _) = space.angle_range_deg();
        let b = action_of(&space, &m);
        assert_eq!(b.angle_deg, lo);
        assert!(b.start_pose < space.start_poses());
    }
}
