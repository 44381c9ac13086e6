//! The service's configuration: `config/default.toml` (embedded in the binary, so it runs from
//! any directory) merged with an optional `--config FILE`, then with environment variables
//! `PUSHLEARN_<SECTION>__<KEY>` (e.g. `PUSHLEARN_SERVER__LISTEN=0.0.0.0:8080`), then with the
//! command-line flags. Later sources win key by key.
//!
//! Unknown keys are refused (a typo in a config file should not silently fall back to a
//! default), and `validate` checks what serde cannot, so that a bad configuration is a clear
//! start-up error naming the key, never a panic later.
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use figment::Figment;
use figment::providers::{Env, Format, Toml};
use serde::{Deserialize, Serialize};

use crate::trial::TrialLimits;

/// The defaults, compiled in.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// Prefix of the environment overrides; `__` separates section and key.
pub const ENV_PREFIX: &str = "PUSHLEARN_";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub server: ServerConfig,
    pub log: LogConfig,
    pub trials: TrialsConfig,
    pub training: TrainingConfig,
    pub scenes: ScenesConfig,
    pub auth: AuthConfig,
    #[serde(default)]
    pub limits: LimitsConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    pub listen: SocketAddr,
    pub data_dir: PathBuf,
    pub body_limit_bytes: usize,
    pub request_timeout_ms: u64,
    pub shutdown_timeout_ms: u64,
    pub db_max_connections: u32,
    #[serde(default = "default_busy_timeout_ms")]
    pub db_busy_timeout_ms: u64,
    /// Largest size of the database file, MiB (0: no limit but the disk's). Past it, writes
    /// fail like on a full disk: new trials are refused with 503 `store_unavailable`.
    #[serde(default)]
    pub db_max_size_mib: u64,
}

fn default_busy_timeout_ms() -> u64 {
    10_000
}

/// `[limits]`: per-client request rate limits (see `api::limits`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Steady rate per client; 0 = no limit.
    pub requests_per_second: u32,
    /// Requests allowed at once above the rate; 0 = `requests_per_second`.
    pub burst: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    Human,
    Json,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogConfig {
    pub format: LogFormat,
    pub level: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialsConfig {
    pub min_steps: usize,
    pub max_steps: usize,
}

impl TrialsConfig {
    pub fn limits(&self) -> TrialLimits {
        TrialLimits {
            min_steps: self.min_steps,
            max_steps: self.max_steps,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    pub debounce_ms: u64,
    pub max_delay_ms: u64,
    pub max_attempts: u32,
    /// Most trials one training job learns before it publishes, so a burst of trials still
    /// yields a model every few seconds.
    pub max_batch: u32,
    /// Nice value of the training threads and of their SQLite statements (0-19; Linux):
    /// training yields the cores to request handling, so predictions do not queue behind it.
    #[serde(default = "default_training_nice")]
    pub nice: i32,
    /// Run the training threads under SCHED_IDLE (Linux), preempted at once by any other
    /// thread, instead of at `nice`: for a machine that serves predictions and little else.
    /// Where other processes keep the cores busy (a robot's tracker), an idle-class thread
    /// gets almost no CPU and learning stalls, so it is off by default.
    #[serde(default)]
    pub idle: bool,
    /// Threads a training job uses for its per-region work (0: one per core).
    #[serde(default)]
    pub threads: usize,
}

fn default_training_nice() -> i32 {
    10
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenesConfig {
    pub default_object_kind: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// May use GET routes only (dashboards).
    Read,
    /// May use every route (robots).
    Write,
}

#[derive(Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenConfig {
    pub token: String,
    pub role: Role,
}

// Tokens are secrets: keep them out of logs and debug output.
impl std::fmt::Debug for TokenConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TokenConfig")
            .field("token", &"<redacted>")
            .field("role", &self.role)
            .finish()
    }
}

#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuthConfig {
    #[serde(default)]
    pub tokens: Vec<TokenConfig>,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {reason}")]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("bad configuration: {0}")]
    Parse(String),
    #[error("bad configuration: {key}: {message}")]
    Invalid { key: &'static str, message: String },
}

impl ConfigError {
    fn invalid(key: &'static str, message: impl Into<String>) -> Self {
        ConfigError::Invalid {
            key,
            message: message.into(),
        }
    }
}

impl Config {
    /// Defaults, then `file`, then the process environment.
    pub fn load(file: Option<&Path>) -> Result<Config, ConfigError> {
        // Only `PUSHLEARN_<SECTION>__<KEY>` is configuration: other `PUSHLEARN_*` variables
        // (the robot's `PUSHLEARN_TOKEN`, a test's `PUSHLEARN_SCREENSHOT`) belong to other
        // tools and must not make the service refuse to start.
        let env = Env::prefixed(ENV_PREFIX)
            .filter(|key| key.as_str().contains("__"))
            .split("__");
        Self::from_figment(Self::figment(file)?.merge(env))
    }

    /// The compiled-in defaults alone (tests and library users start from these).
    pub fn defaults() -> Config {
        Self::from_figment(Figment::from(Toml::string(DEFAULT_TOML)))
            .expect("config/default.toml is valid: checked by the unit tests")
    }

    fn figment(file: Option<&Path>) -> Result<Figment, ConfigError> {
        let mut figment = Figment::from(Toml::string(DEFAULT_TOML));
        if let Some(path) = file {
            // Read it ourselves: figment silently skips a missing file, and a typo in
            // `--config` must be an error.
            std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
                path: path.to_owned(),
                reason,
            })?;
            // `file_exact` records the path, so syntax errors name the file.
            figment = figment.merge(Toml::file_exact(path));
        }
        Ok(figment)
    }

    fn from_figment(figment: Figment) -> Result<Config, ConfigError> {
        let config: Config = figment
            .extract()
            .map_err(|e| ConfigError::Parse(flatten_figment_error(e)))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks the relations serde cannot express.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.trials.min_steps < 3 {
            return Err(ConfigError::invalid(
                "trials.min_steps",
                "must be at least 3 (one transition event needs three steps)",
            ));
        }
        if self.trials.max_steps < self.trials.min_steps {
            return Err(ConfigError::invalid(
                "trials.max_steps",
                "must not be below trials.min_steps",
            ));
        }
        if self.server.body_limit_bytes < 1024 {
            return Err(ConfigError::invalid(
                "server.body_limit_bytes",
                "must be at least 1024",
            ));
        }
        if self.server.request_timeout_ms == 0 {
            return Err(ConfigError::invalid(
                "server.request_timeout_ms",
                "must be positive",
            ));
        }
        if self.server.db_max_connections == 0 {
            return Err(ConfigError::invalid(
                "server.db_max_connections",
                "must be positive",
            ));
        }
        if self.training.max_batch == 0 {
            return Err(ConfigError::invalid(
                "training.max_batch",
                "must be at least 1",
            ));
        }
        if self.training.max_attempts == 0 {
            return Err(ConfigError::invalid(
                "training.max_attempts",
                "must be positive",
            ));
        }
        if self.training.max_delay_ms < self.training.debounce_ms {
            return Err(ConfigError::invalid(
                "training.max_delay_ms",
                "must not be below training.debounce_ms",
            ));
        }
        if self.scenes.default_object_kind.trim().is_empty() {
            return Err(ConfigError::invalid(
                "scenes.default_object_kind",
                "must not be empty",
            ));
        }
        if tracing_subscriber::EnvFilter::try_new(&self.log.level).is_err() {
            return Err(ConfigError::invalid(
                "log.level",
                format!("{:?} is not a tracing filter directive", self.log.level),
            ));
        }
        for (k, t) in self.auth.tokens.iter().enumerate() {
            if t.token.len() < 8 {
                return Err(ConfigError::invalid(
                    "auth.tokens",
                    format!("token #{k} is shorter than 8 characters"),
                ));
            }
        }
        Ok(())
    }

    /// The role a bearer token grants, if it is configured.
    pub fn role_of(&self, token: &str) -> Option<Role> {
        // Compare every token in full so the time taken does not reveal a matching prefix.
        let mut found = None;
        for t in &self.auth.tokens {
            if constant_time_eq(t.token.as_bytes(), token.as_bytes()) {
                found = Some(t.role);
            }
        }
        found
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn flatten_figment_error(e: figment::Error) -> String {
    e.into_iter()
        .map(|e| {
            let key = e.path.join(".");
            let source = e
                .metadata
                .as_ref()
                .map(|m| match &m.source {
                    Some(source) => format!(" (in {source})"),
                    None => format!(" (from {})", m.name),
                })
                .unwrap_or_default();
            if key.is_empty() {
                format!("{}{source}", e.kind)
            } else {
                format!("{key}: {}{source}", e.kind)
            }
        })
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
// figment::Jail's closure type is fixed by figment.
#[allow(clippy::result_large_err)]
mod tests {
    use super::*;

    #[test]
    fn embedded_defaults_are_valid() {
        let c = Config::defaults();
        assert_eq!(c.server.listen.to_string(), "127.0.0.1:8080");
        assert_eq!(c.trials.limits(), TrialLimits::default());
        assert!(c.auth.tokens.is_empty());
        assert_eq!(c.log.format, LogFormat::Human);
    }

    #[test]
    fn file_then_environment_override_defaults() {
        figment::Jail::expect_with(|jail| {
            jail.create_file(
                "over.toml",
                r#"
                [server]
                request_timeout_ms = 1234
                [[auth.tokens]]
                token = "abcdefgh-read"
                role = "read"
                "#,
            )?;
            jail.set_env("PUSHLEARN_SERVER__LISTEN", "127.0.0.1:0");
            jail.set_env("PUSHLEARN_LOG__FORMAT", "json");
            // Other tools' variables are not configuration.
            jail.set_env("PUSHLEARN_TOKEN", "robot-secret");
            let c = Config::load(Some(Path::new("over.toml"))).map_err(|e| e.to_string())?;
            assert_eq!(c.server.request_timeout_ms, 1234);
            assert_eq!(c.server.listen.port(), 0);
            assert_eq!(c.log.format, LogFormat::Json);
            assert_eq!(c.role_of("abcdefgh-read"), Some(Role::Read));
            assert_eq!(c.role_of("abcdefgh-rea"), None);
            // Untouched keys keep their defaults.
            assert_eq!(c.trials.max_steps, 2000);
            Ok(())
        });
    }

    #[test]
    fn bad_configs_are_clear_errors() {
        figment::Jail::expect_with(|jail| {
            jail.create_file("typo.toml", "[server]\nlisten_addr = \"x\"\n")?;
            let e = Config::load(Some(Path::new("typo.toml"))).unwrap_err();
            assert!(e.to_string().contains("listen_addr"), "{e}");

            jail.create_file("syntax.toml", "[server\n")?;
            let e = Config::load(Some(Path::new("syntax.toml"))).unwrap_err();
            assert!(e.to_string().contains("syntax.toml"), "{e}");

            jail.create_file("steps.toml", "[trials]\nmin_steps = 10\nmax_steps = 5\n")?;
            let e = Config::load(Some(Path::new("steps.toml"))).unwrap_err();
            assert!(e.to_string().contains("trials.max_steps"), "{e}");

            jail.create_file("addr.toml", "[server]\nlisten = \"not an address\"\n")?;
            let e = Config::load(Some(Path::new("addr.toml"))).unwrap_err();
            assert!(e.to_string().contains("server.listen"), "{e}");

            let e = Config::load(Some(Path::new("missing.toml"))).unwrap_err();
            assert!(matches!(e, ConfigError::Read { .. }), "{e}");
            Ok(())
        });
    }

    #[test]
    fn tokens_are_redacted_in_debug_output() {
        let t = TokenConfig {
            token: "supersecret".into(),
            role: Role::Write,
        };
        assert!(!format!("{t:?}").contains("supersecret"));
    }
}
