//! `pushlearn backup --data-dir D --output F [--force]`: a consistent online copy of the
//! service's database (SQLite `VACUUM INTO`, see `store::backup`), safe while `pushlearn
//! serve` runs on D. Restore by stopping the service and copying F to `D/pushlearn.sqlite3`.
use std::path::PathBuf;

use clap::Args;

use crate::store::backup::backup;

#[derive(Args, Debug, Clone)]
pub struct BackupArgs {
    /// The service's data directory (the one holding pushlearn.sqlite3).
    #[arg(long, value_name = "DIR")]
    pub data_dir: PathBuf,
    /// The backup file to write.
    #[arg(long, short, value_name = "FILE")]
    pub output: PathBuf,
    /// Overwrite FILE if it exists.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: &BackupArgs) -> anyhow::Result<()> {
    let report =
        super::block_on(async { Ok(backup(&args.data_dir, &args.output, args.force).await?) })?;
    println!(
        "backup written to {}: {} bytes, {} scenes, {} trials",
        report.output.display(),
        report.bytes,
        report.scenes,
        report.trials
    );
    Ok(())
}
