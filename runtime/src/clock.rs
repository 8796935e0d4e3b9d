//! The clocks: CLOCK_MONOTONIC, the one clock every process shares, and the thread CPU clock.

/// `clock_id` now, ns.
#[inline]
fn read_ns(clock_id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec; the callers pass clocks that always exist on Linux.
    unsafe { libc::clock_gettime(clock_id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_MONOTONIC now, ns.
#[inline]
pub fn monotonic_ns() -> u64 {
    read_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time of the calling thread, ns (CLOCK_THREAD_CPUTIME_ID: one syscall, no vDSO path):
/// the evidence that tells a descheduled thread from a thread that computed long.
#[inline]
pub fn thread_cpu_ns() -> u64 {
    read_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so no drift accumulates).
/// Returns at once when the deadline has passed.
#[inline]
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_reaches_its_deadline() {
        let t0 = monotonic_ns();
        let deadline = t0 + 2_000_000;
        sleep_until(deadline);
        assert!(monotonic_ns() >= deadline);
        // A past deadline returns at once.
        sleep_until(t0);
    }

    #[test]
    fn a_sleeping_thread_uses_no_cpu_time_and_a_spinning_one_does() {
        let c0 = thread_cpu_ns();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let slept = thread_cpu_ns() - c0;
        assert!(slept < 5_000_000, "sleeping cost {slept} ns of CPU");
        let (c1, t1) = (thread_cpu_ns(), monotonic_ns());
        while monotonic_ns() - t1 < 5_000_000 {
            std::hint::spin_loop();
        }
        assert!(thread_cpu_ns() > c1, "spinning used CPU time");
    }
}
