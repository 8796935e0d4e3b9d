//! The check every received sample passes before a node uses it: the contract version (a peer
//! built from another contract is refused, naming both versions, in one wording for every
//! process) and, for samples with numbers, finiteness (a non-finite sample is counted and
//! dropped, never used).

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

/// One kind of incoming sample: checks the version, drops and counts non-finite samples.
#[derive(Debug, Clone)]
pub struct Inbox {
    peer: &'static str,
    me: &'static str,
    /// Samples dropped because a number in them was not finite.
    pub rejected: u64,
    /// Samples taken.
    pub accepted: u64,
}

impl Inbox {
    pub fn new(peer: &'static str, me: &'static str) -> Self {
        Self {
            peer,
            me,
            rejected: 0,
            accepted: 0,
        }
    }

    /// `Ok(true)`: use the sample; `Ok(false)`: it was not finite (counted); `Err`: another
    /// contract version (the run cannot go on).
    pub fn admit<T: Stamped + Finite>(&mut self, sample: &T) -> Result<bool, VersionMismatch> {
        check_version(sample, self.peer, self.me)?;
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
        let mut inbox = Inbox::new("the planner", "controller");
        let e = inbox.admit(&r).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("v99") && text.contains(&format!("v{CONTRACT_VERSION}")),
            "{text}"
        );
        assert_eq!((e.theirs, e.ours), (99, CONTRACT_VERSION));
    }

    #[test]
    fn non_finite_samples_are_counted_and_dropped() {
        let mut inbox = Inbox::new("the planner", "controller");
        let mut r = ReferenceSample::default();
        r.header.version = CONTRACT_VERSION;
        assert_eq!(inbox.admit(&r), Ok(true));
        r.position[1] = f64::NAN;
        assert_eq!(inbox.admit(&r), Ok(false));
        assert_eq!((inbox.accepted, inbox.rejected), (1, 1));
    }
}
