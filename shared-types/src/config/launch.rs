//! `[launch]`: how `quadsim run` starts the run's processes. Every key is optional; a
//! command-line option of `quadsim run` (or `./launch.sh`) overrides the key it names, and a key
//! left out keeps the launcher's default (placement by the machine's CPUs and the fleet's size).
//!
//! ```toml
//! [launch.controller]
//! command = ["python3", "python/examples/se3_controller.py"]  # in place of controller-proc
//! core = 1
//! priority = 82        # SCHED_FIFO priority when the run is real-time (--rt)
//! restarts = 3         # restarts of a controller that dies (0: never)
//! host = "remote"      # on the other host, linked by the bridges
//!
//! [launch]
//! remote_host = "ip netns exec B"   # how the other host is reached ("print": print its commands)
//! ```
//!
//! The processes (and only they) read the rest of the scenario; this table is the launcher's.

use super::validate::{invalid, InvalidValue};
use serde::{Deserialize, Serialize};

/// Where a process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Host {
    /// This host, beside the plant (default).
    #[default]
    Local,
    /// The other host of a two-host run (`launch.remote_host`), linked by one bridge per host.
    Remote,
}

/// `[launch.<process>]`: how one process is started.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessLaunch {
    /// The command (program and arguments) run in place of the process's binary, to which the
    /// launcher appends the arguments the binary gets; the controller's only.
    pub command: Option<Vec<String>>,
    /// This host or the other one (not the plant's: it owns the clock).
    pub host: Host,
    /// The CPU of the process's loop.
    pub core: Option<usize>,
    /// Its SCHED_FIFO priority in a real-time run (1..=99).
    pub priority: Option<u8>,
    /// Restarts of the process when it dies, up to this many (the controller's and the
    /// planner's; a dead plant ends the run and the recorder is not restarted).
    pub restarts: Option<u32>,
}

/// The `[launch]` table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LaunchConfig {
    pub plant: ProcessLaunch,
    pub controller: ProcessLaunch,
    pub planner: ProcessLaunch,
    pub recorder: ProcessLaunch,
    /// How the other host is reached: a command prefix of every command run there (e.g.
    /// "ip netns exec B"), or "print" (print the commands and wait for them).
    pub remote_host: Option<String>,
}

impl LaunchConfig {
    /// The processes' tables with their names.
    pub fn processes(&self) -> [(&'static str, &ProcessLaunch); 4] {
        [
            ("plant", &self.plant),
            ("controller", &self.controller),
            ("planner", &self.planner),
            ("recorder", &self.recorder),
        ]
    }

    /// Whether any process runs on the other host.
    pub fn any_remote(&self) -> bool {
        self.processes().iter().any(|(_, p)| p.host == Host::Remote)
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        for (name, p) in self.processes() {
            let key = |k: &str| format!("launch.{name}.{k}");
            if let Some(c) = &p.command {
                if name != "controller" {
                    return Err(invalid(
                        &key("command"),
                        format!("{c:?}"),
                        "only the controller's command can be replaced",
                    ));
                }
                if c.first().is_none_or(|w| w.trim().is_empty()) {
                    return Err(invalid(
                        &key("command"),
                        format!("{c:?}"),
                        "must name a program first, e.g. [\"python3\", \"controller.py\"]",
                    ));
                }
            }
            if let Some(prio) = p.priority.filter(|p| !(1..=99).contains(p)) {
                return Err(invalid(&key("priority"), prio, "must be 1..=99"));
            }
            if name == "plant" && p.host == Host::Remote {
                return Err(invalid(
                    &key("host"),
                    "\"remote\"",
                    "the plant stays on this host (it owns the clock)",
                ));
            }
            if let Some(n) = p.restarts.filter(|&n| n > 0) {
                if name == "plant" || name == "recorder" {
                    return Err(invalid(
                        &key("restarts"),
                        n,
                        "only the controller and the planner are restarted (a dead plant ends the run)",
                    ));
                }
            }
        }
        if self.any_remote() && self.remote_host.is_none() {
            return Err(invalid(
                "launch.remote_host",
                "(none)",
                "a process with host = \"remote\" needs remote_host (a command prefix, or \"print\")",
            ));
        }
        if let Some(h) = self.remote_host.as_deref().filter(|h| h.trim().is_empty()) {
            return Err(invalid(
                "launch.remote_host",
                format!("{h:?}"),
                "must be a command prefix (e.g. \"ip netns exec B\") or \"print\"",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::config::Scenario;
    use std::path::Path;

    fn parse(text: &str) -> Result<Scenario, String> {
        Scenario::from_toml_str(text, Path::new("s.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn a_launch_table_is_read_and_each_bad_key_is_named() {
        let s = parse(
            "[launch]\nremote_host = \"ip netns exec B\"\n[launch.controller]\ncommand = [\"python3\", \"c.py\"]\ncore = 0\npriority = 70\nrestarts = 1\nhost = \"remote\"\n",
        )
        .unwrap();
        assert_eq!(s.launch.controller.core, Some(0));
        assert_eq!(s.launch.controller.priority, Some(70));
        assert!(s.launch.any_remote());
        for (text, key) in [
            (
                "[launch.plant]\ncommand = [\"x\"]\n",
                "launch.plant.command",
            ),
            (
                "[launch.controller]\ncommand = []\n",
                "launch.controller.command",
            ),
            ("[launch.plant]\npriority = 0\n", "launch.plant.priority"),
            ("[launch.plant]\nhost = \"remote\"\n", "launch.plant.host"),
            (
                "[launch.recorder]\nrestarts = 2\n",
                "launch.recorder.restarts",
            ),
            (
                "[launch.planner]\nhost = \"remote\"\n",
                "launch.remote_host",
            ),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(key), "{text}: {e}");
        }
        let e = parse("[launch.controller]\ncpu = 1\n").unwrap_err();
        assert!(e.contains("cpu"), "{e}");
        let e = parse("[launch.controller]\nhost = \"moon\"\n").unwrap_err();
        assert!(e.contains("moon"), "{e}");
    }
}
