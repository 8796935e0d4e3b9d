//! Placement and real-time settings: core pinning, SCHED_FIFO, mlockall, pre-faulting.
//! Each setting that the OS refuses becomes a warning, never a failure.

/// What a process asks of the OS.
#[derive(Debug, Clone, Default)]
pub struct RtSettings {
    /// Pin the calling thread to this CPU id.
    pub core: Option<usize>,
    /// SCHED_FIFO with this priority (1..=99).
    pub fifo_priority: Option<i32>,
    /// mlockall, and how.
    pub lock_memory: MemoryLock,
    /// The run's iceoryx2 prefix: with [`MemoryLock::OnFault`], the process's own
    /// shared-memory segments are locked in full ([`lock_shared_memory`]).
    pub shm_prefix: Option<String>,
}

/// How a process locks its memory.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum MemoryLock {
    /// No locking: pages may be reclaimed and fault back in.
    #[default]
    Off,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): every mapped page is made resident and kept,
    /// including all of the binary's text, every thread stack and every shared-memory slot.
    All,
    /// mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT): a page is kept once touched, so only what
    /// the process uses is resident; the first touch of a page still faults (the loop's pages are
    /// touched during the warm-up; `steady_page_faults` in each report counts any later fault).
    OnFault,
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
    let flags = match settings.lock_memory {
        MemoryLock::Off => None,
        MemoryLock::All => Some(libc::MCL_CURRENT | libc::MCL_FUTURE),
        MemoryLock::OnFault => Some(libc::MCL_CURRENT | libc::MCL_FUTURE | libc::MCL_ONFAULT),
    };
    if let Some(flags) = flags {
        // SAFETY: plain syscall with flags.
        let rc = unsafe { libc::mlockall(flags) };
        if rc != 0 {
            warnings.push(format!(
                "mlockall refused ({}); pages may fault in the loop. Raise RLIMIT_MEMLOCK or run as root",
                std::io::Error::last_os_error()
            ));
        } else if settings.lock_memory == MemoryLock::OnFault {
            if let Some(prefix) = &settings.shm_prefix {
                if let Err(e) = lock_shared_memory(prefix) {
                    warnings.push(format!(
                        "locking the shared-memory segments refused ({e}); a lagging subscriber may make the loop fault"
                    ));
                }
            }
        }
    }
    prefault_stack();
    warnings
}

/// Stack size of the helper threads next to a loop (recorder, watchdog): with mlockall every
/// byte of a thread's stack is resident, and the default 2 MiB per thread was most of a
/// process's locked memory. The helpers only format lines and scan iceoryx2's node registry (no
/// recursion); every test that runs them (failsafe, recorder, soak) runs them with this stack.
pub const AUX_THREAD_STACK: usize = 256 * 1024;

/// Makes the calling helper thread an ordinary one, away from the loop: SCHED_OTHER, and allowed
/// on every online CPU but `loop_core` (when another one exists). A thread inherits its
/// creator's FIFO priority and CPU; a helper that scans iceoryx2's node registry at the loop's
/// priority on the loop's CPU delays the loop's wake-ups (docs/REALTIME.md, "Helper threads").
/// Refusals are ignored: the helper then runs as it was created.
pub fn demote_current_thread(loop_core: Option<usize>) {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid param pointer; 0 is the calling thread.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    let cpus = online_cpus();
    // SAFETY: cpu_set_t is plain data; CPU_ZERO / CPU_SET write inside it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let mut any = false;
    for cpu in 0..cpus {
        if Some(cpu) != loop_core || cpus == 1 {
            // SAFETY: cpu < online CPUs <= CPU_SETSIZE.
            unsafe { libc::CPU_SET(cpu, &mut set) };
            any = true;
        }
    }
    if any {
        // SAFETY: valid set of the right size; 0 is the calling thread.
        unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    }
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

/// Locks and makes resident every writable mapping of this run's shared memory (files
/// `/dev/shm/<prefix>*` mapped `rw-s`: the iceoryx2 data segments of this process's publishers):
/// `mlock` populates the whole range. Under [`MemoryLock::OnFault`] this keeps a lagging
/// subscriber (say a paused recorder, which holds a full buffer of samples) from making a
/// publisher fault in fresh sample slots on the loop; without it, pausing the recorder for 2 s
/// cost the plant 106 page faults. Peers' segments, mapped read-only, are left to fault in
/// (a minor fault of a page already in memory). Returns the bytes locked.
pub fn lock_shared_memory(prefix: &str) -> std::io::Result<u64> {
    lock_mappings(|perms, path| {
        perms.starts_with("rw")
            && path
                .strip_prefix("/dev/shm/")
                .is_some_and(|file| file.starts_with(prefix))
    })
}

/// Locks and makes resident the main malloc arena (the `[heap]` mapping) as it is now. Under
/// [`MemoryLock::OnFault`] a page of the arena that was never touched faults, and becomes
/// resident, the first time an allocation lands on it: before this the controller's loop thread
/// took up to 27 such minor faults in 10 minutes and its RSS crept up by up to 100 KiB (after a
/// registry scan, see docs/REALTIME.md, "Memory"). Called at the end of the warm-up, with the
/// arena at its full size, it leaves later growth of the RSS to real growth of the arena.
/// Returns the bytes locked.
pub fn lock_heap() -> std::io::Result<u64> {
    lock_mappings(|_, path| path == "[heap]")
}

/// The end of a loop's warm-up: under [`MemoryLock::OnFault`], [`lock_heap`]. Returns the bytes
/// locked, `None` when the mode does not ask for it or the OS refused (then pages fault in as
/// before; the report's `steady_page_faults` shows it).
pub fn settle_heap(lock: MemoryLock) -> Option<u64> {
    (lock == MemoryLock::OnFault)
        .then(lock_heap)
        .and_then(Result::ok)
}

/// `mlock`s every mapping of this process that `wanted(perms, path)` selects, from
/// `/proc/self/maps`; returns the bytes locked.
fn lock_mappings(wanted: impl Fn(&str, &str) -> bool) -> std::io::Result<u64> {
    let maps = std::fs::read_to_string("/proc/self/maps")?;
    let mut locked = 0u64;
    for line in maps.lines() {
        let mut fields = line.split_whitespace();
        let (Some(range), Some(perms), Some(path)) = (fields.next(), fields.next(), fields.nth(3))
        else {
            continue;
        };
        if !wanted(perms, path) {
            continue;
        }
        let Some((start, end)) = range.split_once('-') else {
            continue;
        };
        let (Ok(start), Ok(end)) = (
            usize::from_str_radix(start, 16),
            usize::from_str_radix(end, 16),
        ) else {
            continue;
        };
        // SAFETY: the range is one of this process's own mappings, as listed by the kernel.
        let rc = unsafe { libc::mlock(start as *const libc::c_void, end - start) };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
        locked += (end - start) as u64;
    }
    Ok(locked)
}

/// Page faults of the calling thread so far: (minor, major), from getrusage(RUSAGE_THREAD).
pub fn thread_page_faults() -> (u64, u64) {
    // SAFETY: getrusage writes into the zeroed struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointer to an rusage.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) };
    if rc != 0 {
        return (0, 0);
    }
    (usage.ru_minflt as u64, usage.ru_majflt as u64)
}

/// Resident set size of this process, bytes (`VmRSS` in /proc/self/status), if readable.
pub fn rss_bytes() -> Option<u64> {
    status_kib(None, ["VmRSS:"]).map(|[kib]| kib * 1024)
}

/// Peak resident set size of this process so far, bytes (`VmHWM` in /proc/self/status): what the
/// process needed at its most, whatever it freed before its report.
pub fn peak_rss_bytes() -> Option<u64> {
    status_kib(None, ["VmHWM:"]).map(|[kib]| kib * 1024)
}

/// Fields of `/proc/<pid>/status` (`None`: this process) that are given in kB, in the order
/// asked (say `["RssAnon:", "RssFile:"]`); `None` when the file or any field is missing.
pub fn status_kib<const N: usize>(pid: Option<u32>, fields: [&str; N]) -> Option<[u64; N]> {
    let path = match pid {
        Some(pid) => format!("/proc/{pid}/status"),
        None => "/proc/self/status".to_string(),
    };
    let status = std::fs::read_to_string(path).ok()?;
    let mut values = [0u64; N];
    for (value, field) in values.iter_mut().zip(fields) {
        *value = status
            .lines()
            .find_map(|l| l.strip_prefix(field))?
            .split_whitespace()
            .next()?
            .parse()
            .ok()?;
    }
    Some(values)
}

/// Steal time per CPU from /proc/stat (`cpu`, `cpu0`, ...), ms: time the hypervisor gave our
/// vCPU to something else. None when /proc/stat cannot be read. Not for a 1 kHz path.
pub fn steal_ms() -> Option<Vec<(String, u64)>> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as u64;
    Some(
        text.lines()
            .filter(|l| l.starts_with("cpu"))
            .filter_map(|l| {
                let mut f = l.split_whitespace();
                let name = f.next()?.to_string();
                // user nice system idle iowait irq softirq steal
                let steal: u64 = f.nth(7)?.parse().ok()?;
                Some((name, steal * 1000 / hz))
            })
            .collect(),
    )
}
