//! `GET /v1/scenes/{scene}/regions` and `…/regions/{id}/machine` (DESIGN §8): the region tree
//! of the published model, and one region's machine (JSON or Graphviz DOT).
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extractors::{ApiPath, ApiQuery};
use super::predict::published;
use super::scenes::find_scene;
use crate::ssm::Machine;

/// The region tree and one region's machine.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/v1/scenes/{scene}/regions", get(regions))
        .route("/v1/scenes/{scene}/regions/{id}/machine", get(machine))
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct SplitView {
    /// The motor-command component cut.
    pub dim: usize,
    pub threshold: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RegionView {
    pub id: usize,
    pub parent: Option<usize>,
    /// Lower then upper child; empty for a leaf.
    pub children: Vec<usize>,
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
                id: r.id,
                parent: r.parent,
                children: r.split.map(|(_, c)| c.to_vec()).unwrap_or_default(),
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
    pub region: usize,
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
                region,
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
