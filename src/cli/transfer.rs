//! `pushlearn export` and `pushlearn import`: a scene's trials as JSON lines, over the HTTP API.
//!
//! Export pages through `GET /v1/scenes/{scene}/trials` (`EXPORT_PAGE` per page, in id order) and writes
//! one `Trial` JSON per line — the trial's own fields without the service's id, region and
//! arrival time, i.e. exactly a `POST …/trials` body (and the format of `pushlearn sim`).
//!
//! Import posts each non-blank line as it is, with `Idempotency-Key: import-<sha256 of the
//! line>`: re-importing a file (or resuming an interrupted import) stores nothing twice,
//! because the service replays the first result for a known key and the same line is the same
//! body. Two byte-identical lines are therefore one trial. A refused line is reported with its
//! line number and the service's error, and the import goes on; the exit status is non-zero if
//! any line was refused. The service does all validation, so import refuses exactly what a
//! robot's POST would.
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use sha2::{Digest, Sha256};

use super::client::{ApiClient, ServiceArgs, path_segment};
use crate::trial::Trial;

#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    /// Write here instead of stdout.
    #[arg(long, short, value_name = "FILE")]
    pub output: Option<PathBuf>,
}

#[derive(Args, Debug, Clone)]
pub struct ImportArgs {
    #[command(flatten)]
    pub service: ServiceArgs,
    /// JSON lines, one trial per line (`-` for stdin).
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
}

/// Counts of an import.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ImportReport {
    pub lines: usize,
    pub created: usize,
    pub already_present: usize,
    /// (line number, 1-based; the service's error).
    pub refused: Vec<(usize, String)>,
}

/// The idempotency key of an imported line.
pub fn line_key(line: &str) -> String {
    let digest = Sha256::digest(line.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("import-{hex}")
}

/// Trials per `GET …/trials` page of an export: a reply stays a few MB however long the trials.
pub const EXPORT_PAGE: usize = 250;

/// Writes every trial of `scene` as JSON lines; returns how many.
pub async fn export_trials(
    client: &ApiClient,
    scene: &str,
    out: &mut dyn Write,
) -> anyhow::Result<usize> {
    #[derive(serde::Deserialize)]
    struct Page {
        trials: Vec<Trial>,
        #[serde(default)]
        next_after: Option<i64>,
    }
    let mut after = 0i64;
    let mut n = 0;
    loop {
        let path = format!(
            "/v1/scenes/{}/trials?after={after}&limit={EXPORT_PAGE}",
            path_segment(scene)
        );
        let reply = client
            .get(&path)
            .await
            .with_context(|| format!("GET {}", client.url(&path)))?;
        anyhow::ensure!(
            reply.is_success(),
            "GET {}: {}",
            client.url(&path),
            reply.describe_error()
        );
        // Trial ignores the id, region and created_ms of each listed trial.
        let page: Page = serde_json::from_value(reply.body)
            .with_context(|| format!("GET {}: unexpected reply", client.url(&path)))?;
        for trial in &page.trials {
            serde_json::to_writer(&mut *out, trial)?;
            out.write_all(b"\n")?;
            n += 1;
        }
        match page.next_after {
            Some(next) if next > after => after = next,
            _ => break,
        }
    }
    out.flush()?;
    Ok(n)
}

/// Posts every non-blank line of `input` as a trial of `scene`.
pub async fn import_trials(
    client: &ApiClient,
    scene: &str,
    input: &mut dyn BufRead,
) -> anyhow::Result<ImportReport> {
    let path = format!("/v1/scenes/{}/trials", path_segment(scene));
    let mut report = ImportReport::default();
    let mut buf = Vec::new();
    let mut number = 0usize;
    loop {
        buf.clear();
        if input.read_until(b'\n', &mut buf)? == 0 {
            break;
        }
        number += 1;
        let Ok(text) = std::str::from_utf8(&buf) else {
            report
                .refused
                .push((number, "the line is not valid UTF-8".into()));
            continue;
        };
        let line = text.trim_end_matches(['\n', '\r']);
        if line.trim().is_empty() {
            continue;
        }
        report.lines += 1;
        let reply = client
            .post_idempotent(&path, line.as_bytes(), &line_key(line), 6)
            .await
            .with_context(|| format!("line {number}"))?;
        if reply.is_success() {
            if reply.replayed {
                report.already_present += 1;
            } else {
                report.created += 1;
            }
        } else if reply.status.is_client_error() && reply.status.as_u16() != 429 {
            report.refused.push((number, reply.describe_error()));
        } else {
            // A server-side failure is not the line's fault: stop rather than skip data.
            anyhow::bail!("line {number}: {}", reply.describe_error());
        }
    }
    Ok(report)
}

pub fn run_export(args: &ExportArgs) -> anyhow::Result<()> {
    let client = args.service.client()?;
    let n = super::block_on(async {
        match &args.output {
            Some(path) => {
                let file = std::fs::File::create(path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                export_trials(&client, &args.service.scene, &mut BufWriter::new(file)).await
            }
            None => {
                let stdout = std::io::stdout();
                export_trials(&client, &args.service.scene, &mut stdout.lock()).await
            }
        }
    })?;
    eprintln!("exported {n} trials of scene {:?}", args.service.scene);
    Ok(())
}

pub fn run_import(args: &ImportArgs) -> anyhow::Result<()> {
    let client = args.service.client()?;
    let report = super::block_on(async {
        if args.file.as_os_str() == "-" {
            let stdin = std::io::stdin();
            import_trials(&client, &args.service.scene, &mut stdin.lock()).await
        } else {
            let file = std::fs::File::open(&args.file)
                .with_context(|| format!("cannot open {}", args.file.display()))?;
            import_trials(
                &client,
                &args.service.scene,
                &mut std::io::BufReader::new(file),
            )
            .await
        }
    })?;
    for (line, error) in &report.refused {
        eprintln!("{}:{line}: refused: {error}", args.file.display());
    }
    eprintln!(
        "imported {} lines into scene {:?}: {} new, {} already present, {} refused",
        report.lines,
        args.service.scene,
        report.created,
        report.already_present,
        report.refused.len()
    );
    anyhow::ensure!(
        report.refused.is_empty(),
        "{} of {} lines were refused (lines {})",
        report.refused.len(),
        report.lines,
        report
            .refused
            .iter()
            .map(|(n, _)| n.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_stable_visible_ascii_and_short() {
        let k = line_key("{\"a\":1}");
        assert_eq!(k, line_key("{\"a\":1}"));
        assert_ne!(k, line_key("{\"a\":2}"));
        assert_eq!(k.len(), "import-".len() + 64);
        assert!(k.bytes().all(|b| b.is_ascii_graphic()));
    }
}
