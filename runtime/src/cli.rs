//! Options every process takes, and the files every process writes at exit.

use crate::histogram::Latency;
use crate::realtime::{MemoryLock, RtSettings};
use shared_types::config::{ConfigError, Scenario};
use std::path::{Path, PathBuf};

/// Options shared by plant-proc, controller-proc and planner-proc.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Scenario file (TOML) shared by every process of the run; the paper's scenario when
    /// omitted.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// iceoryx2 prefix of this run: processes talk only to peers with the same prefix.
    #[arg(long, value_name = "PREFIX", default_value = shared_types::services::DEFAULT_PREFIX)]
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
    /// Overrides fleet.vehicles of the scenario: the number of vehicles N (give all processes
    /// the same).
    #[arg(long, value_name = "N")]
    pub vehicles: Option<u32>,
    /// Lockstep run: the plant waits for every command instead of the clock, and no sample is
    /// ever lost: a publisher waits for a full subscriber (give every process of a run the same).
    #[arg(long)]
    pub lockstep: bool,
    /// A helper thread on this CPU shares the fleet's per-vehicle work of every tick with the
    /// loop (same scheduling as the loop; worth it from about 100 vehicles); default: none.
    #[arg(long, value_name = "CPU")]
    pub helper_core: Option<usize>,
    /// Fly the controller on the estimate: turns on `[estimator]` with `controller_input =
    /// "estimate"` (the scenario's `[sensors]` must be enabled; give every process of the run
    /// the same).
    #[arg(long)]
    pub estimator: bool,
    /// Testing only: stamp published samples with this contract version (peers must refuse it).
    #[arg(long, value_name = "N", hide = true)]
    pub contract_version: Option<u32>,
}

impl CommonArgs {
    /// The loop's crew: a helper thread named `name` on `--helper-core`, scheduled like the
    /// loop, or the loop's thread alone.
    pub fn crew(&self, name: &str) -> std::io::Result<crate::crew::Crew> {
        match self.helper_core {
            None => Ok(crate::crew::Crew::alone()),
            Some(core) => {
                let cpus = crate::realtime::online_cpus();
                if core >= cpus {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        format!(
                            "--helper-core {core}: this machine has CPUs 0..{}",
                            cpus - 1
                        ),
                    ));
                }
                let settings = crate::realtime::RtSettings {
                    core: Some(core),
                    fifo_priority: self.fifo,
                    ..Default::default()
                };
                crate::crew::Crew::with_helper(name, move || {
                    for w in crate::realtime::apply(&settings) {
                        eprintln!("{w}");
                    }
                })
            }
        }
    }

    /// The scenario file (or the paper's scenario) with `--duration` and `--vehicles` applied
    /// and validated.
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        let mut s = Scenario::load_or_paper(self.config.as_deref())?;
        let origin = |flag: &str| self.config.clone().unwrap_or_else(|| PathBuf::from(flag));
        if let Some(d) = self.duration {
            s.run.duration = d;
            s.run.validate().map_err(|source| ConfigError::Invalid {
                path: origin("--duration"),
                source,
            })?;
        }
        if self.estimator {
            s.fly_on_estimate().map_err(|source| ConfigError::Invalid {
                path: origin("--estimator"),
                source,
            })?;
        }
        if let Some(n) = self.vehicles {
            s.fleet.vehicles = n;
            s.validate().map_err(|source| ConfigError::Invalid {
                path: origin("--vehicles"),
                source,
            })?;
        }
        Ok(s)
    }

    /// The contract version this process stamps on its samples.
    pub fn version(&self) -> u32 {
        self.contract_version
            .unwrap_or(shared_types::CONTRACT_VERSION)
    }

    /// How this run's services deliver: lossless in lockstep, latest-wins in real time.
    pub fn delivery(&self) -> crate::ipc::Delivery {
        if self.lockstep {
            crate::ipc::Delivery::Lossless
        } else {
            crate::ipc::Delivery::Latest
        }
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

/// An error and its causes on one line, each cause once: a cause whose text the message already
/// holds (an error that prints its source and also returns it from `source()`) is not repeated.
pub fn error_text(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let t = c.to_string();
        if !text.contains(&t) {
            text.push_str(": ");
            text.push_str(&t);
        }
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("scenario file x.toml: {source}")]
    struct Outer {
        source: Inner,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("vehicle.mass = -1 is invalid: must be a finite number > 0")]
    struct Inner;

    #[test]
    fn a_cause_the_message_already_holds_is_printed_once() {
        let text = error_text(&Outer { source: Inner });
        assert_eq!(
            text,
            "scenario file x.toml: vehicle.mass = -1 is invalid: must be a finite number > 0"
        );
    }
}
