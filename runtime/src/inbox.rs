//! The check every received sample passes before a node uses it: the contract version (a peer
//! built from another contract is refused, naming both versions, in one wording for every
//! process), the fleet size (a peer sized for another N is refused, naming both) and, for
//! samples with numbers, finiteness (a non-finite sample is counted and dropped, never used).

use shared_types::{Finite, Stamped, CONTRACT_VERSION};

/// A sample from a peer built from another contract version.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{peer} sent a sample of contract v{theirs}, this {me} has v{ours}; rebuild all the \
     binaries from one checkout"
)]
pub struct VersionMismatch {
    /// Who sent it ("the plant", "the controller", ...).
    pub peer: &'static str,
    /// Who refused it ("plant", "controller", ...).
    pub me: &'static str,
    pub theirs: u32,
    pub ours: u32,
}

/// A sample from a peer sized for another fleet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{peer} is sized for a fleet of {theirs} vehicles, this {me} for {ours}; give every process \
     of the run the same [fleet] vehicles"
)]
pub struct FleetMismatch {
    pub peer: &'static str,
    pub me: &'static str,
    pub theirs: u32,
    pub ours: u32,
}

/// Why a peer's sample cannot be used at all (the run cannot go on).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error(transparent)]
    Version(#[from] VersionMismatch),
    #[error(transparent)]
    Fleet(#[from] FleetMismatch),
}

/// Refuses a sample whose header carries another contract version than this binary's.
pub fn check_version<T: Stamped>(
    sample: &T,
    peer: &'static str,
    me: &'static str,
) -> Result<(), VersionMismatch> {
    let theirs = sample.header().version;
    if theirs == CONTRACT_VERSION {
        Ok(())
    } else {
        Err(VersionMismatch {
            peer,
            me,
            theirs,
            ours: CONTRACT_VERSION,
        })
    }
}

/// Refuses a sample of another contract version, or of a publisher sized for a fleet other
/// than `vehicles`.
pub fn check_contract<T: Stamped>(
    sample: &T,
    vehicles: u32,
    peer: &'static str,
    me: &'static str,
) -> Result<(), Refusal> {
    check_version(sample, peer, me)?;
    let theirs = sample.header().vehicles;
    if theirs == vehicles {
        Ok(())
    } else {
        Err(FleetMismatch {
            peer,
            me,
            theirs,
            ours: vehicles,
        }
        .into())
    }
}

/// One kind of incoming sample: checks the version, drops and counts non-finite samples.
#[derive(Debug, Clone)]
pub struct Inbox {
    peer: &'static str,
    me: &'static str,
    vehicles: u32,
    /// Samples dropped because a number in them was not finite.
    pub rejected: u64,
    /// Samples taken.
    pub accepted: u64,
}

impl Inbox {
    /// An inbox of a process sized for `vehicles`.
    pub fn new(peer: &'static str, me: &'static str, vehicles: u32) -> Self {
        Self {
            peer,
            me,
            vehicles,
            rejected: 0,
            accepted: 0,
        }
    }

    /// `Ok(true)`: use the sample; `Ok(false)`: it was not finite (counted); `Err`: another
    /// contract version (the run cannot go on).
    pub fn admit<T: Stamped + Finite>(&mut self, sample: &T) -> Result<bool, Refusal> {
        check_contract(sample, self.vehicles, self.peer, self.me)?;
        if sample.is_finite() {
            self.accepted += 1;
            Ok(true)
        } else {
            self.rejected += 1;
            Ok(false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::ReferenceSample;

    #[test]
    fn another_version_is_refused_naming_both() {
        let mut r = ReferenceSample::default();
        r.header.version = 99;
        let mut inbox = Inbox::new("the planner", "controller", 1);
        let e = inbox.admit(&r).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("v99") && text.contains(&format!("v{CONTRACT_VERSION}")),
            "{text}"
        );
        let Refusal::Version(e) = e else {
            panic!("{e:?}")
        };
        assert_eq!((e.theirs, e.ours), (99, CONTRACT_VERSION));
    }

    #[test]
    fn another_fleet_size_is_refused_naming_both() {
        let mut r = ReferenceSample::default();
        r.header.version = CONTRACT_VERSION;
        r.header.vehicles = 16;
        let mut inbox = Inbox::new("the planner", "controller", 1000);
        let e = inbox.admit(&r).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("16 vehicles") && text.contains("for 1000"),
            "{text}"
        );
        assert_eq!(
            e,
            Refusal::Fleet(FleetMismatch {
                peer: "the planner",
                me: "controller",
                theirs: 16,
                ours: 1000
            })
        );
    }

    #[test]
    fn non_finite_samples_are_counted_and_dropped() {
        let mut inbox = Inbox::new("the planner", "controller", 1);
        let mut r = ReferenceSample::default();
        r.header.version = CONTRACT_VERSION;
        r.header.vehicles = 1;
        assert_eq!(inbox.admit(&r), Ok(true));
        r.position[1] = f64::NAN;
        assert_eq!(inbox.admit(&r), Ok(false));
        assert_eq!((inbox.accepted, inbox.rejected), (1, 1));
    }
}
