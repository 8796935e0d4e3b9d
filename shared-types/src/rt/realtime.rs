//! Placement and real-time settings: core pinning, SCHED_FIFO, mlockall, pre-faulting.
//! Each setting that the OS refuses becomes a warning, never a failure.

/// What a process asks of the OS.
#[derive(Debug, Clone, Default)]
pub struct RtSettings {
    /// Pin the calling thread to this CPU id.
    pub core: Option<usize>,
    /// SCHED_FIFO with this priority (1..=99).
    pub fifo_priority: Option<i32>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
}

/// Applies the settings to the calling thread; returns one warning per refused setting.
pub fn apply(settings: &RtSettings) -> Vec<String> {
    let mut warnings = Vec::new();
    if let Some(core) = settings.core {
        if !core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            warnings.push(format!(
                "could not pin to CPU {core} (this machine has {} CPUs online)",
                online_cpus()
            ));
        }
    }
    if let Some(prio) = settings.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: valid param pointer; 0 is the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            warnings.push(format!(
                "SCHED_FIFO priority {prio} refused ({}); running as SCHED_OTHER. Run as root or grant CAP_SYS_NICE / an rtprio limit",
                std::io::Error::last_os_error()
            ));
        }
    }
    if settings.lock_memory {
        // SAFETY: plain syscall with flags.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc != 0 {
            warnings.push(format!(
                "mlockall refused ({}); pages may fault in the loop. Raise RLIMIT_MEMLOCK or run as root",
                std::io::Error::last_os_error()
            ));
        }
    }
    prefault_stack();
    warnings
}

/// Number of CPUs online.
pub fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n > 0 {
        n as usize
    } else {
        1
    }
}

/// Touches 256 KiB of stack so the loop never takes a page fault on it.
#[inline(never)]
pub fn prefault_stack() {
    let mut buf = [0u8; 256 * 1024];
    for i in (0..buf.len()).step_by(4096) {
        // SAFETY: in-bounds volatile write to keep the compiler from removing the loop.
        unsafe { std::ptr::write_volatile(&mut buf[i], 1) };
    }
    std::hint::black_box(&buf);
}

/// Resident set size of this process, bytes (from /proc/self/statm), if readable.
pub fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * page.max(4096) as u64)
}
