//! Options every process takes, and the files every process writes at exit.

use super::histogram::Latency;
use super::realtime::{MemoryLock, RtSettings};
use crate::config::{ConfigError, Scenario};
use std::path::{Path, PathBuf};

/// Options shared by plant-proc, controller-proc and planner-proc.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Scenario file (TOML) shared by all three processes; the paper's scenario when omitted.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 prefix of this run: processes talk only to peers with the same prefix.
    #[arg(long, value_name = "PREFIX", default_value = crate::services::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Output folder for histograms and this process's summary (created if missing).
    #[arg(long, value_name = "DIR", default_value = "runs/latest")]
    pub out: PathBuf,
    /// Readiness file (a FIFO from the launch script): one line is written once the ports are up.
    #[arg(long, value_name = "PATH")]
    pub ready_file: Option<PathBuf>,
    /// Pin the loop thread to this CPU.
    #[arg(long, value_name = "CPU")]
    pub core: Option<usize>,
    /// Run the loop thread as SCHED_FIFO with this priority (1-99); a refusal is a warning.
    #[arg(long, value_name = "PRIO", value_parser = clap::value_parser!(i32).range(1..=99))]
    pub fifo: Option<i32>,
    /// Lock memory with mlockall: `all` (every mapped page, the default when the flag has no
    /// value), `on-fault` (each page once touched) or `off`; a refusal is a warning.
    #[arg(long, value_name = "MODE", num_args = 0..=1, default_missing_value = "all", default_value = "off")]
    pub mlock: MemoryLock,
    /// Overrides run.duration of the scenario, seconds (give all three processes the same).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Testing only: stamp published samples with this contract version (peers must refuse it).
    #[arg(long, value_name = "N", hide = true)]
    pub contract_version: Option<u32>,
}

impl CommonArgs {
    /// The scenario file (or the paper's scenario) with `--duration` applied and validated.
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        let mut s = Scenario::load_or_paper(self.config.as_deref())?;
        if let Some(d) = self.duration {
            s.run.duration = d;
            let origin = self
                .config
                .clone()
                .unwrap_or_else(|| PathBuf::from("--duration"));
            s.run.validate().map_err(|source| ConfigError::Invalid {
                path: origin,
                source,
            })?;
        }
        Ok(s)
    }

    /// The contract version this process stamps on its samples.
    pub fn version(&self) -> u32 {
        self.contract_version.unwrap_or(crate::CONTRACT_VERSION)
    }

    pub fn rt_settings(&self) -> RtSettings {
        RtSettings {
            core: self.core,
            fifo_priority: self.fifo,
            lock_memory: self.mlock,
            shm_prefix: Some(self.prefix.clone()),
        }
    }
}

/// Writes `<name>.json` and one `<hist.name>.hgrm` per histogram into `out`.
pub fn write_outputs(
    out: &Path,
    name: &str,
    summary: &serde_json::Value,
    hists: &[&Latency],
) -> std::io::Result<()> {
    std::fs::create_dir_all(out)?;
    for h in hists {
        std::fs::write(out.join(format!("{}.hgrm", h.name)), h.to_hgrm())?;
    }
    let text = serde_json::to_string_pretty(summary).unwrap_or_else(|_| "{}".to_string());
    std::fs::write(out.join(format!("{name}.json")), text + "\n")
}
