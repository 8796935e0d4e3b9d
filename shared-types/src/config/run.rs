//! `[run]`: run settings.

use super::validate::{invalid, positive, InvalidValue};
use serde::{Deserialize, Serialize};

/// Run settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Simulated duration, s (the paper's scenario: 40 s).
    pub duration: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self { duration: 40.0 }
    }
}

impl RunConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        positive("run.duration", self.duration)?;
        if self.duration > 7.0 * 24.0 * 3600.0 {
            return Err(invalid(
                "run.duration",
                self.duration,
                "must be at most one week (604800 s)",
            ));
        }
        Ok(())
    }
}
