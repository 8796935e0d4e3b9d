//! Service names of the contract. Every run lives under its own iceoryx2 `global.prefix`
//! (see [`validate_run_prefix`]), so the names below never collide between parallel runs.

/// State samples, plant -> controller (and recorders).
pub const STATE: &str = "quadsim/state";
/// Wake-up event for [`STATE`]: "state k was published".
pub const STATE_EVENT: &str = "quadsim/state/event";
/// Actuator commands, controller -> plant.
pub const COMMAND: &str = "quadsim/command";
/// Wake-up event for [`COMMAND`].
pub const COMMAND_EVENT: &str = "quadsim/command/event";
/// Reference samples, planner -> controller, published ahead of time.
pub const REFERENCE: &str = "quadsim/reference";
/// Wake-up event for [`REFERENCE`]: "new reference samples were published".
pub const REFERENCE_EVENT: &str = "quadsim/reference/event";
/// Requests to the planner ([`crate::ReferenceRequest`]), controller -> planner; a request with
/// [`crate::FLAG_END_OF_RUN`] ends the planner.
pub const REFERENCE_REQUEST: &str = "quadsim/reference/request";
/// Wake-up event for [`REFERENCE_REQUEST`].
pub const REFERENCE_REQUEST_EVENT: &str = "quadsim/reference/request/event";

/// Cycle reports ([`crate::CycleReport`]), plant -> recorders; no wake-up event (recorders poll).
pub const CYCLE: &str = "quadsim/cycle";

/// Sensor samples ([`crate::SensorSample`]), plant -> estimator (and recorders), every tick of
/// a run with `[sensors]`, published before the state.
pub const SENSORS: &str = "quadsim/sensors";
/// Wake-up event for [`SENSORS`].
pub const SENSORS_EVENT: &str = "quadsim/sensors/event";
/// Estimated states ([`crate::VehicleState`]), estimator -> controller (and recorders): what a
/// controller flies on when its input is the estimate. Same layout as [`STATE`], so a
/// controller takes either without a change.
pub const ESTIMATE: &str = "quadsim/estimate";
/// Wake-up event for [`ESTIMATE`].
pub const ESTIMATE_EVENT: &str = "quadsim/estimate/event";
/// The estimator's account of each tick ([`crate::EstimateStatus`]), estimator -> plant (its
/// deadline evidence) and recorders; no wake-up event (they poll).
pub const ESTIMATE_STATUS: &str = "quadsim/estimate/status";

/// The services a controller takes its states from and is woken by: the plant's true state,
/// or the estimator's estimate.
pub fn controller_input(estimate: bool) -> (&'static str, &'static str) {
    if estimate {
        (ESTIMATE, ESTIMATE_EVENT)
    } else {
        (STATE, STATE_EVENT)
    }
}

/// Default iceoryx2 prefix when none is given.
pub const DEFAULT_PREFIX: &str = "quadsim_";

/// Errors of a run prefix.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PrefixError {
    #[error("run prefix {0:?} is invalid: use 1 to 32 characters from [A-Za-z0-9_-]")]
    Invalid(String),
}

/// A run prefix becomes part of shared-memory file names: keep it short and file-name safe.
pub fn validate_run_prefix(prefix: &str) -> Result<(), PrefixError> {
    let ok = !prefix.is_empty()
        && prefix.len() <= 32
        && prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(PrefixError::Invalid(prefix.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_checked() {
        assert!(validate_run_prefix("run_42-a").is_ok());
        assert!(validate_run_prefix("").is_err());
        assert!(validate_run_prefix("a/b").is_err());
        assert!(validate_run_prefix(&"x".repeat(33)).is_err());
    }
}
