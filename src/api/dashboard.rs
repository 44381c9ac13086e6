//! The dashboard at `GET /`: one HTML page with its script and style sheet, embedded in the
//! binary with `include_str!` so the service works offline and needs no build step, CDN or
//! npm (issue 6, "Dashboard"; DESIGN §8).
//!
//! The page polls the learner's JSON endpoints (`/v1/scenes`, `…/regions`,
//! `…/metrics/history`, `…/metrics/action-map`, `…/regions/{id}/machine`) about every 2 s and
//! draws its charts as SVG with small hand-written helpers (`charts.js`): the action space as
//! a map (start pose × push angle, [`super::action_map`]) coloured by visits, reward or
//! prequential error at a trial count chosen with a slider (issue 11), normErrorL per region
//! over trials learnt and
//! the share of the last k trials routed to each region (the thesis's Figs. 35–37, §6.2),
//! prequential one-step NRMSE against persistence, the region tree, the training queue and
//! runs, and one region's trajectory machine as a graph.
//!
//! Readings where the issue is silent: the action-frequency window is k = 20 trials (the
//! thesis's window for Fig. 35) over the learner's `actions` list, which routes every learnt
//! trial to the leaf its motor command falls in *now* (so split parents drop out); with more
//! than eight regions, the eight that matter (the leaves with the highest normErrorL, the
//! regions with the largest current share) get colours and a legend and the others are drawn
//! as grey context; validation is drawn as running means of 10 over the raw points; the
//! machine shown by default is the leaf with the most states; edges are labelled only while
//! there are at most a dozen arrows (hover titles and a list of the likeliest transitions
//! carry the rest); "recent visits" on the map are the last 50 trials learnt; a tree of more
//! than 60 regions opens collapsed below depth 2 (the path to the selected region stays open)
//! and what the user opens or closes is kept in the URL (`collapsed=`, like `color=` and `t=`
//! of the map), so a view can be shared and reloaded.
//!
//! Auth reading: the page and its assets are public — they are static and hold no data —
//! so a browser can open `/` without a header. With `[[auth.tokens]]` configured, the page is
//! opened as `/?token=TOKEN` and its script sends that token as `Authorization: Bearer` on
//! every API request (it moves the token into the tab's `sessionStorage` and out of the
//! address bar, so it does not linger in the history); the API itself keeps requiring it. A `Content-Security-Policy` limits
//! the page to its own origin, which also makes any accidental external reference fail
//! loudly in tests instead of silently working online only.
use axum::Router;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;

const INDEX_HTML: &str = include_str!("dashboard/index.html");
const CHARTS_JS: &str = include_str!("dashboard/charts.js");
const APP_JS: &str = include_str!("dashboard/app.js");
const STYLE_CSS: &str = include_str!("dashboard/style.css");

/// `connect-src 'self'`: the script may only talk to this service.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; \
    style-src 'self'; connect-src 'self'; img-src 'self' data:; base-uri 'none'; \
    form-action 'none'; frame-ancestors 'none'";

/// Paths of the page and its assets, with their content types (for tests and docs).
pub const ASSETS: [(&str, &str); 4] = [
    ("/", "text/html; charset=utf-8"),
    ("/dashboard/charts.js", "text/javascript; charset=utf-8"),
    ("/dashboard/app.js", "text/javascript; charset=utf-8"),
    ("/dashboard/style.css", "text/css; charset=utf-8"),
];

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            // The assets change with the binary only; revalidate so an upgrade shows at once.
            (header::CACHE_CONTROL, "no-cache"),
            (header::CONTENT_SECURITY_POLICY, CONTENT_SECURITY_POLICY),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            // The token travels in the page's query string; keep it out of Referer headers.
            (header::REFERRER_POLICY, "no-referrer"),
        ],
        body,
    )
        .into_response()
}

#[utoipa::path(get, path = "/", tag = "ops",
    responses((status = 200, description = "The dashboard (HTML). Public: it holds no data; \
        with tokens configured open it as `/?token=TOKEN` (a read token suffices).",
        body = String, content_type = "text/html")))]
pub async fn index() -> Response {
    asset(ASSETS[0].1, INDEX_HTML)
}

async fn charts_js() -> Response {
    asset(ASSETS[1].1, CHARTS_JS)
}

async fn app_js() -> Response {
    asset(ASSETS[2].1, APP_JS)
}

async fn style_css() -> Response {
    asset(ASSETS[3].1, STYLE_CSS)
}

/// The public routes of the dashboard. Generic over the state so that tests can serve the
/// page beside fixture endpoints.
pub fn routes<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route(ASSETS[0].0, get(index))
        .route(ASSETS[1].0, get(charts_js))
        .route(ASSETS[2].0, get(app_js))
        .route(ASSETS[3].0, get(style_css))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn page_references_only_embedded_assets() {
        for (path, _) in &ASSETS[1..] {
            assert!(INDEX_HTML.contains(path), "index.html does not load {path}");
        }
        for text in [INDEX_HTML, CHARTS_JS, APP_JS, STYLE_CSS] {
            // The SVG namespace URI is an identifier, not something fetched.
            let stripped = text.replace("http://www.w3.org/2000/svg", "");
            assert!(
                !stripped.contains("http://") && !stripped.contains("https://"),
                "an external URL in the dashboard assets"
            );
        }
    }
}
