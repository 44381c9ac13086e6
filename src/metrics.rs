//! The service's Prometheus metrics (`GET /metrics`), every name prefixed `pushlearn_`.
//!
//! Kept in one struct that the API, the worker and the (future) learner share through
//! `AppState`, so a metric is declared once with its help text. Encoded with
//! `prometheus-client` in the OpenMetrics text format, which Prometheus scrapes natively.
//! Counters get the `_total` suffix from the encoder.
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

type FloatGauge = Gauge<f64, AtomicU64>;

/// Content type of the encoded metrics.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct SceneLabels {
    pub scene: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct CodeLabels {
    pub code: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct OutcomeLabels {
    pub outcome: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RegionLabels {
    pub scene: String,
    pub region: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RouteLabels {
    pub method: String,
    pub route: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ResponseLabels {
    pub method: String,
    pub route: String,
    pub status: u16,
}

type HistogramFamily<L> = Family<L, Histogram, fn() -> Histogram>;

fn latency_histogram() -> Histogram {
    // 0.1 ms .. ~3.3 s: predictions should sit in the lowest buckets, ingestion a few higher.
    Histogram::new(exponential_buckets(0.0001, 2.0, 16))
}

pub struct Metrics {
    registry: Registry,
    pub trials_ingested: Family<SceneLabels, Counter>,
    pub trials_refused: Family<CodeLabels, Counter>,
    pub idempotent_replays: Counter,
    pub training_runs: Family<OutcomeLabels, Counter>,
    pub training_duration_seconds: Histogram,
    pub training_batch_items: Histogram,
    pub model_bytes_written: Counter,
    pub queue_depth: Gauge,
    pub model_version: Family<RegionLabels, Gauge>,
    pub norm_error_l: Family<RegionLabels, FloatGauge>,
    pub reanchor_rate: Family<SceneLabels, FloatGauge>,
    pub model_load_failures: Counter,
    pub http_requests: Family<ResponseLabels, Counter>,
    pub http_request_duration_seconds: HistogramFamily<RouteLabels>,
    pub ready: Gauge,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Metrics {
        let mut registry = Registry::with_prefix("pushlearn");
        let trials_ingested = Family::<SceneLabels, Counter>::default();
        registry.register(
            "trials_ingested",
            "Trials stored (idempotent replays not counted)",
            trials_ingested.clone(),
        );
        let trials_refused = Family::<CodeLabels, Counter>::default();
        registry.register(
            "trials_refused",
            "Trial posts refused, by error code",
            trials_refused.clone(),
        );
        let idempotent_replays = Counter::default();
        registry.register(
            "idempotent_replays",
            "Trial posts answered from an earlier post with the same Idempotency-Key",
            idempotent_replays.clone(),
        );
        let training_runs = Family::<OutcomeLabels, Counter>::default();
        registry.register(
            "training_runs",
            "Training jobs run, by outcome (ok, failed)",
            training_runs.clone(),
        );
        let training_duration_seconds = Histogram::new(exponential_buckets(0.001, 2.0, 18));
        registry.register(
            "training_duration_seconds",
            "Wall time of one training job",
            training_duration_seconds.clone(),
        );
        let training_batch_items = Histogram::new(exponential_buckets(1.0, 2.0, 12));
        registry.register(
            "training_batch_items",
            "Queue rows handled by one training job (debouncing merges them)",
            training_batch_items.clone(),
        );
        let model_bytes_written = Counter::default();
        registry.register(
            "model_bytes_written",
            "Bytes of model rows (encoded) that training runs committed to the store",
            model_bytes_written.clone(),
        );
        let queue_depth = Gauge::default();
        registry.register(
            "training_queue_depth",
            "Pending training-queue rows",
            queue_depth.clone(),
        );
        let model_version = Family::<RegionLabels, Gauge>::default();
        registry.register(
            "model_version",
            "Version of the model published for a region",
            model_version.clone(),
        );
        let norm_error_l = Family::<RegionLabels, FloatGauge>::default();
        registry.register(
            "norm_error_l",
            "normErrorL (Def. 15) of a leaf region's input quantizer: the active learner's reward",
            norm_error_l.clone(),
        );
        let reanchor_rate = Family::<SceneLabels, FloatGauge>::default();
        registry.register(
            "reanchor_rate",
            "Share of long-term prediction steps re-anchored, on the trials learnt most recently \
             (each predicted before it was learnt)",
            reanchor_rate.clone(),
        );
        let model_load_failures = Counter::default();
        registry.register(
            "model_load_failures",
            "Stored models that failed to load at start-up (corrupt or old format); each is \
             relearnt from the stored trials",
            model_load_failures.clone(),
        );
        let http_requests = Family::<ResponseLabels, Counter>::default();
        registry.register(
            "http_requests",
            "HTTP requests answered, by route template and status",
            http_requests.clone(),
        );
        let http_request_duration_seconds: HistogramFamily<RouteLabels> =
            Family::new_with_constructor(latency_histogram);
        registry.register(
            "http_request_duration_seconds",
            "HTTP request latency by route template",
            http_request_duration_seconds.clone(),
        );
        let ready = Gauge::default();
        registry.register(
            "ready",
            "1 once migrations ran and the training worker started",
            ready.clone(),
        );
        Metrics {
            registry,
            trials_ingested,
            trials_refused,
            idempotent_replays,
            training_runs,
            training_duration_seconds,
            training_batch_items,
            model_bytes_written,
            queue_depth,
            model_version,
            norm_error_l,
            reanchor_rate,
            model_load_failures,
            http_requests,
            http_request_duration_seconds,
            ready,
        }
    }

    /// Registers a metric that another part of the service (the learner) owns.
    pub fn registry_mut(&mut self) -> &mut Registry {
        &mut self.registry
    }

    /// The OpenMetrics text of every metric.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }

    pub fn observe_request(&self, method: &str, route: &str, status: u16, seconds: f64) {
        self.http_requests
            .get_or_create(&ResponseLabels {
                method: method.to_owned(),
                route: route.to_owned(),
                status,
            })
            .inc();
        self.http_request_duration_seconds
            .get_or_create(&RouteLabels {
                method: method.to_owned(),
                route: route.to_owned(),
            })
            .observe(seconds);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_prefixed_and_labels_encoded() {
        let m = Metrics::new();
        m.trials_ingested
            .get_or_create(&SceneLabels {
                scene: "default".into(),
            })
            .inc_by(3);
        m.observe_request("POST", "/v1/scenes/{scene}/trials", 201, 0.002);
        m.queue_depth.set(7);
        let text = m.encode();
        assert!(
            text.contains("pushlearn_trials_ingested_total{scene=\"default\"} 3"),
            "{text}"
        );
        assert!(text.contains("pushlearn_training_queue_depth 7"), "{text}");
        assert!(
            text.contains(
                "pushlearn_http_request_duration_seconds_count{method=\"POST\",route=\"/v1/scenes/{scene}/trials\"} 1"
            ),
            "{text}"
        );
        for line in text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.is_empty())
        {
            assert!(line.starts_with("pushlearn_"), "{line}");
        }
    }
}
