//! Fault injection at a publisher (settings: `[faults]` of the scenario). Off by default; when a
//! fault is set, its effect (a sleep, a dropped or poisoned sample) is the point.

use shared_types::config::ChannelFaults;

/// What to do with the sample about to be published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Publish,
    Drop,
    /// Publish it with a NaN in it (the receiver must reject it).
    Poison,
}

/// Applies one channel's faults.
#[derive(Debug, Clone)]
pub struct Injector {
    faults: ChannelFaults,
    active: bool,
    published: u64,
    stalled: bool,
    pub dropped: u64,
    pub poisoned: u64,
}

impl Injector {
    pub fn new(faults: &ChannelFaults) -> Self {
        Self {
            active: faults.any(),
            faults: faults.clone(),
            published: 0,
            stalled: false,
            dropped: 0,
            poisoned: 0,
        }
    }

    /// Does a [`Action::Poison`] poison vehicle `i`'s entry (`[faults.*] vehicles`)?
    #[inline]
    pub fn poisons_vehicle(&self, i: u32) -> bool {
        self.faults.poisons_vehicle(i)
    }

    /// Before publishing the sample of tick `k`: sleeps for a delay or a stall, and decides.
    #[inline]
    pub fn before_publish(&mut self, k: u64) -> Action {
        if !self.active {
            return Action::Publish;
        }
        self.published += 1;
        if self.faults.delay_us > 0 {
            std::thread::sleep(std::time::Duration::from_micros(self.faults.delay_us));
        }
        if !self.stalled && self.faults.stall_at.is_some_and(|t| k >= t) {
            self.stalled = true;
            std::thread::sleep(std::time::Duration::from_millis(self.faults.stall_ms));
        }
        if self.faults.drops(k, self.published) {
            self.dropped += 1;
            return Action::Drop;
        }
        if self.faults.poisons(k) && (self.faults.nan_until.is_some() || self.poisoned == 0) {
            self.poisoned += 1;
            return Action::Poison;
        }
        Action::Publish
    }
}
