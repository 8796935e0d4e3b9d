//! `[faults]` section: fault injection for tests and what-if runs. Everything is off by default.

use super::{invalid, InvalidValue};
use serde::{Deserialize, Serialize};

/// Faults injected on one channel by its publisher.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelFaults {
    /// Drop every n-th sample (0: never).
    pub drop_every: u64,
    /// Drop every sample with tick index in [drop_from, drop_until).
    pub drop_from: Option<u64>,
    pub drop_until: Option<u64>,
    /// Delay every sample by this many microseconds before publishing (0: none).
    pub delay_us: u64,
    /// At this tick, stall the publisher for `stall_ms` milliseconds (once).
    pub stall_at: Option<u64>,
    pub stall_ms: u64,
    /// Replace the sample of this tick by one holding NaN (the receiver must reject it).
    pub nan_at: Option<u64>,
    /// With `nan_at`: every sample of a tick in [nan_at, nan_until) holds NaN.
    pub nan_until: Option<u64>,
    /// The vehicles of a fleet whose entries are poisoned by `nan_at` (empty: all of them).
    /// Drops, delays and stalls act on the whole sample, which carries every vehicle.
    pub vehicles: Vec<u32>,
}

impl ChannelFaults {
    pub fn validate(&self, field: &str) -> Result<(), InvalidValue> {
        if let (Some(a), Some(b)) = (self.drop_from, self.drop_until) {
            if a >= b {
                return Err(invalid(
                    &format!("{field}.drop_from"),
                    a,
                    "must be below drop_until",
                ));
            }
        }
        if let (Some(a), Some(b)) = (self.nan_at, self.nan_until) {
            if a >= b {
                return Err(invalid(
                    &format!("{field}.nan_at"),
                    a,
                    "must be below nan_until",
                ));
            }
        }
        if self.nan_until.is_some() && self.nan_at.is_none() {
            return Err(invalid(
                &format!("{field}.nan_until"),
                self.nan_until.unwrap_or(0),
                "needs nan_at (the first poisoned tick)",
            ));
        }
        if self.delay_us > 1_000_000 {
            return Err(invalid(
                &format!("{field}.delay_us"),
                self.delay_us,
                "must be at most 1000000",
            ));
        }
        if self.stall_ms > 60_000 {
            return Err(invalid(
                &format!("{field}.stall_ms"),
                self.stall_ms,
                "must be at most 60000",
            ));
        }
        Ok(())
    }

    /// Is the sample of tick `k` poisoned?
    pub fn poisons(&self, k: u64) -> bool {
        match (self.nan_at, self.nan_until) {
            (Some(a), Some(b)) => (a..b).contains(&k),
            (Some(a), None) => k == a,
            _ => false,
        }
    }

    /// Does `nan_at` poison vehicle `i`'s entry?
    pub fn poisons_vehicle(&self, i: u32) -> bool {
        self.vehicles.is_empty() || self.vehicles.contains(&i)
    }

    /// True when any fault is set.
    pub fn any(&self) -> bool {
        *self != Self::default()
    }

    /// Should the sample of tick `k` (the `n`-th published, from 1) be dropped?
    pub fn drops(&self, k: u64, n: u64) -> bool {
        (self.drop_every > 0 && n.is_multiple_of(self.drop_every))
            || match (self.drop_from, self.drop_until) {
                (Some(a), Some(b)) => (a..b).contains(&k),
                (Some(a), None) => k >= a,
                _ => false,
            }
    }
}

/// Faults of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsConfig {
    /// State samples (plant -> controller).
    pub state: ChannelFaults,
    /// Commands (controller -> plant).
    pub command: ChannelFaults,
    /// References (planner -> controller).
    pub reference: ChannelFaults,
}

impl FaultsConfig {
    pub fn validate(&self) -> Result<(), InvalidValue> {
        self.state.validate("faults.state")?;
        self.command.validate("faults.command")?;
        self.reference.validate("faults.reference")
    }
}
