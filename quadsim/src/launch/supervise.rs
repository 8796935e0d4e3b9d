//! The supervisor's decisions, apart from the operating system: start order and readiness
//! (with a timeout), restarts up to a limit, a dead plant ending the run, the grace period
//! after the plant's end, the exit status. Everything it does to processes, files, the clock
//! and the terminal goes through [`Host`], so that the tests drive it with a fake spawner on a
//! fake clock (as the nodes are tested), and `os::OsHost` is the real one.

use super::spec::{Ended, ProcessSpec, Role, RunStatus};
use std::collections::BTreeMap;
use std::time::Duration;

/// A started process, as the host knows it.
pub type ChildId = usize;

/// What the supervisor needs from the machine.
pub trait Host {
    /// Starts `spec` (its `--ready-file` appended when it takes one).
    fn spawn(&mut self, spec: &ProcessSpec) -> std::io::Result<ChildId>;
    /// How the child ended, if it has.
    fn try_wait(&mut self, child: ChildId) -> Option<Ended>;
    /// Asks the child to stop (SIGTERM).
    fn terminate(&mut self, child: ChildId);
    /// Waits until the child has ended.
    fn wait(&mut self, child: ChildId) -> Ended;
    /// The next readiness line, waiting at most `timeout` (the fake host's clock moves by it).
    fn ready_line(&mut self, timeout: Duration) -> Option<String>;
    /// Time since the supervisor began.
    fn now(&self) -> Duration;
    /// Whether SIGINT or SIGTERM reached this process.
    fn interrupted(&self) -> bool;
    /// A message for the user (standard error).
    fn say(&mut self, line: &str);
    /// Prints the last lines of a process's log.
    fn log_tail(&mut self, spec: &ProcessSpec);
    /// Keeps a dead process's log before its restart overwrites it (`<role>.<n>.log`).
    fn archive_log(&mut self, spec: &ProcessSpec, n: u32);
}

/// One step of the start-up.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Start a process; nothing is awaited.
    Spawn(ProcessSpec),
    /// Wait until each of these lines was read (in any order), while the watched processes
    /// live; `announce`: say when each arrives (the other host's processes).
    Await {
        lines: Vec<String>,
        watch: Vec<Role>,
        timeout: Duration,
        announce: bool,
    },
    /// Print a line (the other host's commands).
    Say(String),
}

impl Step {
    /// Start `spec` and wait for its readiness line.
    pub fn start(spec: ProcessSpec, timeout: Duration) -> [Step; 2] {
        let role = spec.role;
        [
            Step::Spawn(spec),
            Step::Await {
                lines: vec![role.ready_line()],
                watch: vec![role],
                timeout,
                announce: false,
            },
        ]
    }
}

/// The supervisor's policy constants.
#[derive(Debug, Clone, Copy)]
pub struct Policy {
    /// How long a restarted process may take to be ready.
    pub ready_timeout: Duration,
    /// After the plant's end, how long the others get to end on its last state.
    pub grace: Duration,
    /// How often processes are polled while the run flies.
    pub poll: Duration,
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            ready_timeout: Duration::from_secs(120),
            grace: Duration::from_secs(5),
            poll: Duration::from_millis(20),
        }
    }
}

/// How the supervised part of a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub status: RunStatus,
    /// How each process ended, by role name (for `summary.json`).
    pub ended: BTreeMap<String, String>,
    /// Restarts per role.
    pub restarted: BTreeMap<Role, u32>,
    /// Whether the flight began (then the run's summary is written whatever died).
    pub flying: bool,
}

struct Proc {
    spec: ProcessSpec,
    child: ChildId,
    alive: bool,
}

/// Starts a run's processes in order and supervises them until the plant's end.
pub struct Supervisor<'h, H: Host> {
    host: &'h mut H,
    policy: Policy,
    procs: Vec<Proc>,
    ended: BTreeMap<String, String>,
    restarted: BTreeMap<Role, u32>,
    stopping: bool,
    flying: bool,
}

/// A run that must stop now: the message, and whose logs to show.
struct Failure {
    message: String,
    tails: Vec<Role>,
}

impl<'h, H: Host> Supervisor<'h, H> {
    pub fn new(host: &'h mut H, policy: Policy) -> Self {
        Supervisor {
            host,
            policy,
            procs: Vec::new(),
            ended: BTreeMap::new(),
            restarted: BTreeMap::new(),
            stopping: false,
            flying: false,
        }
    }

    /// Runs the start-up `steps`, then supervises until every process has ended.
    pub fn run(mut self, steps: Vec<Step>) -> Outcome {
        let result = self.start_up(steps).and_then(|()| {
            self.flying = true;
            self.supervise()
        });
        let status = match result {
            Ok(status) => status,
            Err(f) => self.fail(f),
        };
        Outcome {
            status,
            ended: self.ended,
            restarted: self.restarted,
            flying: self.flying,
        }
    }

    fn start_up(&mut self, steps: Vec<Step>) -> Result<(), Failure> {
        for step in steps {
            match step {
                Step::Spawn(spec) => self.spawn(spec)?,
                Step::Say(line) => self.host.say(&line),
                Step::Await {
                    lines,
                    watch,
                    timeout,
                    announce,
                } => self.await_lines(lines, &watch, timeout, announce)?,
            }
        }
        Ok(())
    }

    fn spawn(&mut self, spec: ProcessSpec) -> Result<(), Failure> {
        match self.host.spawn(&spec) {
            Ok(child) => {
                self.procs.retain(|p| p.spec.role != spec.role);
                self.procs.push(Proc {
                    spec,
                    child,
                    alive: true,
                });
                Ok(())
            }
            Err(e) => Err(Failure {
                message: format!("cannot start {} ({:?}): {e}", spec.label, spec.argv),
                tails: vec![],
            }),
        }
    }

    fn find(&self, role: Role) -> Option<usize> {
        self.procs.iter().position(|p| p.spec.role == role)
    }

    /// Reaps `i` if it ended; its ending is recorded.
    fn reap(&mut self, i: usize) -> Option<Ended> {
        if !self.procs[i].alive {
            return None;
        }
        let e = self.host.try_wait(self.procs[i].child)?;
        self.procs[i].alive = false;
        self.ended
            .insert(self.procs[i].spec.role.name().to_string(), e.to_string());
        Some(e)
    }

    fn await_lines(
        &mut self,
        mut lines: Vec<String>,
        watch: &[Role],
        timeout: Duration,
        announce: bool,
    ) -> Result<(), Failure> {
        let first = watch.first().map_or("the run", |r| r.name()).to_string();
        let deadline = self.host.now() + timeout;
        while !lines.is_empty() {
            if let Some(line) = self.host.ready_line(Duration::from_millis(100)) {
                let Some(k) = lines.iter().position(|l| *l == line) else {
                    return Err(Failure {
                        message: format!(
                            "unexpected readiness line '{line}' while starting {first}"
                        ),
                        tails: watch.to_vec(),
                    });
                };
                lines.remove(k);
                if announce {
                    let who = line.trim_end_matches(" ready");
                    self.host.say(&format!("{who} is up on the other host"));
                }
                continue;
            }
            if self.host.interrupted() {
                self.stopping = true;
                return Err(Failure {
                    message: format!("stopped while starting {first}"),
                    tails: vec![],
                });
            }
            for &w in watch {
                let Some(i) = self.find(w) else { continue };
                if let Some(e) = self.reap(i) {
                    // A peer that died first (a planner that refused the controller's
                    // contract) is shown too.
                    let mut tails = vec![w];
                    for j in 0..self.procs.len() {
                        if j != i && (!self.procs[j].alive || self.reap(j).is_some()) {
                            tails.push(self.procs[j].spec.role);
                        }
                    }
                    return Err(Failure {
                        message: format!(
                            "{} exited before it was ready (status {})",
                            self.procs[i].spec.label,
                            e.code()
                        ),
                        tails,
                    });
                }
            }
            if self.host.now() >= deadline {
                let waited: Vec<_> = lines.iter().map(|l| format!("'{l}'")).collect();
                return Err(Failure {
                    message: format!(
                        "{first} was not ready within {} s (no {} on the readiness pipe)",
                        timeout.as_secs_f64(),
                        waited.join(", ")
                    ),
                    tails: watch.to_vec(),
                });
            }
        }
        Ok(())
    }

    fn alive(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.procs.len()).filter(|&i| self.procs[i].alive)
    }

    fn terminate_all(&mut self) {
        let alive: Vec<_> = self.alive().collect();
        for i in alive {
            self.host.terminate(self.procs[i].child);
        }
    }

    /// Supervises the flight: returns the status, or a failure that ends the run now.
    fn supervise(&mut self) -> Result<RunStatus, Failure> {
        let mut status = RunStatus::Completed;
        let mut plant_done_at: Option<Duration> = None;
        let mut stopped_late = false;
        while self.alive().next().is_some() {
            if !self.stopping && self.host.interrupted() {
                self.stopping = true;
                self.terminate_all();
            }
            // A short wait; readiness lines after the start-up are not awaited.
            let _ = self.host.ready_line(self.policy.poll);
            if let Some(done) = plant_done_at {
                // The plant finished: the others end on its last state, or are stopped.
                if !stopped_late && self.host.now() >= done + self.policy.grace {
                    stopped_late = true;
                    let alive: Vec<_> = self.alive().collect();
                    for i in alive {
                        let label = self.procs[i].spec.label.clone();
                        self.host
                            .say(&format!("{label} did not end with the run; stopping it"));
                        self.host.terminate(self.procs[i].child);
                    }
                }
                let alive: Vec<_> = self.alive().collect();
                for i in alive {
                    let Some(e) = self.reap(i) else { continue };
                    let spec = self.procs[i].spec.clone();
                    if spec.role.is_bridge() && e.code() == 3 {
                        self.host.say(&format!(
                            "{} lost frames on the link (bridge-*.json counts them)",
                            spec.label
                        ));
                        if status == RunStatus::Completed {
                            status = RunStatus::LogLoss;
                        }
                    } else if !e.success() && !e.terminated() && !self.stopping {
                        status = RunStatus::Failed;
                        self.host
                            .say(&format!("{} ended with status {}", spec.label, e.code()));
                        self.host.log_tail(&spec);
                    }
                }
                continue;
            }
            let alive: Vec<_> = self.alive().collect();
            for i in alive {
                if !self.procs[i].alive {
                    continue;
                }
                let Some(e) = self.reap(i) else { continue };
                let spec = self.procs[i].spec.clone();
                if spec.role == Role::Plant {
                    if !e.success() && !self.stopping {
                        return Err(Failure {
                            message: format!(
                                "plant-proc failed (exit status {}); stopped the others",
                                e.code()
                            ),
                            tails: vec![Role::Plant],
                        });
                    }
                    plant_done_at = Some(self.host.now());
                    continue;
                }
                if e.success() || self.stopping {
                    continue;
                }
                // Did the plant die too (e.g. the whole host went down)?
                if let Some(p) = self.find(Role::Plant) {
                    if !self.procs[p].alive {
                        continue;
                    }
                    if self.reap(p).is_some() {
                        return Err(Failure {
                            message: format!(
                                "plant-proc died (and {} with it); stopped the others",
                                spec.label
                            ),
                            tails: vec![Role::Plant],
                        });
                    }
                }
                let done = self.restarted.get(&spec.role).copied().unwrap_or(0);
                if done < spec.restarts {
                    // The plant's failsafe flies the vehicle while a new process takes over.
                    let n = done + 1;
                    self.restarted.insert(spec.role, n);
                    self.host.say(&format!(
                        "{} died (exit status {}); restarting it ({n}/{})",
                        spec.label,
                        e.code(),
                        spec.restarts
                    ));
                    self.host.archive_log(&spec, n);
                    let timeout = self.policy.ready_timeout;
                    let [spawn, wait] = Step::start(spec.restart(), timeout);
                    self.start_up(vec![spawn, wait])?;
                } else {
                    status = RunStatus::Failed;
                    self.host.say(&format!(
                        "{} died (exit status {}); the flight goes on without it",
                        spec.label,
                        e.code()
                    ));
                    self.host.log_tail(&spec);
                }
            }
        }
        Ok(if self.stopping {
            RunStatus::Stopped
        } else {
            status
        })
    }

    /// Stops every process, records how each ended, shows the logs named: status 1.
    fn fail(&mut self, f: Failure) -> RunStatus {
        self.host.say(&f.message);
        self.terminate_all();
        let alive: Vec<_> = self.alive().collect();
        for i in alive {
            let e = self.host.wait(self.procs[i].child);
            self.procs[i].alive = false;
            self.ended
                .insert(self.procs[i].spec.role.name().to_string(), e.to_string());
        }
        for role in f.tails {
            if let Some(i) = self.find(role) {
                let spec = self.procs[i].spec.clone();
                self.host.log_tail(&spec);
            }
        }
        RunStatus::Failed
    }
}

#[cfg(test)]
mod tests {
    //! The supervisor on a fake spawner and a fake clock: each spawned process follows a
    //! script (ready after some time, exit with some status at some time).
    use super::*;
    use crate::launch::spec::Stderr;
    use std::collections::VecDeque;
    use std::ffi::OsString;

    const MS: Duration = Duration::from_millis(1);

    /// What a fake process does, from its spawn.
    #[derive(Clone, Copy)]
    struct Script {
        ready_after: Option<Duration>,
        exit_after: Option<(Duration, Ended)>,
    }

    impl Script {
        fn ready_then_exit(after: Duration, e: Ended) -> Self {
            Script {
                ready_after: Some(MS),
                exit_after: Some((after, e)),
            }
        }
        fn ready_forever() -> Self {
            Script {
                ready_after: Some(MS),
                exit_after: None,
            }
        }
    }

    struct FakeChild {
        role: Role,
        argv: Vec<OsString>,
        born: Duration,
        script: Script,
        announced: bool,
        ended: Option<Ended>,
    }

    #[derive(Default)]
    struct FakeHost {
        now: Duration,
        /// Scripts per role, in spawn order (the last one repeats).
        scripts: BTreeMap<Role, VecDeque<Script>>,
        children: Vec<FakeChild>,
        said: Vec<String>,
        tails: Vec<Role>,
        archived: Vec<(Role, u32)>,
        interrupt_at: Option<Duration>,
    }

    impl FakeHost {
        fn script(&mut self, role: Role, s: &[Script]) {
            self.scripts.insert(role, s.iter().copied().collect());
        }
        fn spawned(&self, role: Role) -> Vec<&FakeChild> {
            self.children.iter().filter(|c| c.role == role).collect()
        }
        fn said(&self, what: &str) -> bool {
            self.said.iter().any(|s| s.contains(what))
        }
        fn step_to(&mut self, t: Duration) {
            self.now = t;
            for c in &mut self.children {
                if c.ended.is_none() {
                    if let Some((after, e)) = c.script.exit_after {
                        if t >= c.born + after {
                            c.ended = Some(e);
                        }
                    }
                }
            }
        }
    }

    impl Host for FakeHost {
        fn spawn(&mut self, spec: &ProcessSpec) -> std::io::Result<ChildId> {
            let q = self.scripts.get_mut(&spec.role).expect("a script per role");
            let script = if q.len() > 1 {
                q.pop_front().unwrap()
            } else {
                q[0]
            };
            self.children.push(FakeChild {
                role: spec.role,
                argv: spec.argv.clone(),
                born: self.now,
                script,
                announced: false,
                ended: None,
            });
            Ok(self.children.len() - 1)
        }
        fn try_wait(&mut self, child: ChildId) -> Option<Ended> {
            self.children[child].ended
        }
        fn terminate(&mut self, child: ChildId) {
            let c = &mut self.children[child];
            if c.ended.is_none() {
                c.ended = Some(Ended::Signaled(libc::SIGTERM));
            }
        }
        fn wait(&mut self, child: ChildId) -> Ended {
            self.children[child].ended.expect("terminated first")
        }
        fn ready_line(&mut self, timeout: Duration) -> Option<String> {
            let until = self.now + timeout;
            let mut t = self.now;
            while t < until {
                t += MS;
                self.step_to(t);
                if self.interrupt_at.is_some_and(|i| t >= i) {
                    return None;
                }
                for c in &mut self.children {
                    if c.announced || c.ended.is_some() {
                        continue;
                    }
                    if let Some(r) = c.script.ready_after {
                        if t >= c.born + r {
                            c.announced = true;
                            return Some(c.role.ready_line());
                        }
                    }
                }
            }
            None
        }
        fn now(&self) -> Duration {
            self.now
        }
        fn interrupted(&self) -> bool {
            self.interrupt_at.is_some_and(|i| self.now >= i)
        }
        fn say(&mut self, line: &str) {
            self.said.push(line.to_string());
        }
        fn log_tail(&mut self, spec: &ProcessSpec) {
            self.tails.push(spec.role);
        }
        fn archive_log(&mut self, spec: &ProcessSpec, n: u32) {
            self.archived.push((spec.role, n));
        }
    }

    fn spec(role: Role, argv: &[&str], restarts: u32) -> ProcessSpec {
        ProcessSpec {
            role,
            label: format!("{role}-proc"),
            argv: argv.iter().map(OsString::from).collect(),
            ready_file: true,
            log: format!("{role}.log").into(),
            stderr: Stderr::Log,
            restarts,
            restart_argv: None,
        }
    }

    /// The three processes of a run, in the launcher's order.
    fn three(controller_argv: &[&str], restarts: u32) -> Vec<Step> {
        let t = Duration::from_secs(10);
        let mut planner = spec(Role::Planner, &["planner-proc", "--exclusive"], restarts);
        planner.restart_argv = Some(vec!["planner-proc".into()]);
        let mut steps = Vec::new();
        steps.extend(Step::start(planner, t));
        steps.extend(Step::start(
            spec(Role::Controller, controller_argv, restarts),
            t,
        ));
        steps.extend(Step::start(spec(Role::Plant, &["plant-proc"], 0), t));
        steps
    }

    fn policy() -> Policy {
        Policy {
            ready_timeout: Duration::from_secs(10),
            ..Policy::default()
        }
    }

    fn plant_ends_at(host: &mut FakeHost, secs: u64) {
        host.script(
            Role::Plant,
            &[Script::ready_then_exit(
                Duration::from_secs(secs),
                Ended::Exited(0),
            )],
        );
    }

    #[test]
    fn a_clean_run_starts_in_order_and_ends_with_the_plant() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 4);
        // The others end on the plant's last state.
        host.script(
            Role::Planner,
            &[Script::ready_then_exit(
                Duration::from_millis(4010),
                Ended::Exited(0),
            )],
        );
        host.script(
            Role::Controller,
            &[Script::ready_then_exit(
                Duration::from_millis(4010),
                Ended::Exited(0),
            )],
        );
        let o = Supervisor::new(&mut host, policy()).run(three(&["controller-proc"], 3));
        assert_eq!(o.status, RunStatus::Completed);
        assert!(o.flying);
        let order: Vec<_> = host.children.iter().map(|c| c.role).collect();
        assert_eq!(order, [Role::Planner, Role::Controller, Role::Plant]);
        assert_eq!(o.ended["plant"], "exit status 0");
        assert!(host.said.is_empty(), "{:?}", host.said);
    }

    #[test]
    fn a_dying_controller_is_restarted_up_to_the_limit_then_the_flight_goes_on() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 60);
        host.script(Role::Planner, &[Script::ready_forever()]);
        let dies = Script::ready_then_exit(Duration::from_secs(2), Ended::Signaled(9));
        host.script(Role::Controller, &[dies]);
        // A path with a space: the restart runs the same argv, word for word.
        let argv = ["/opt/my controllers/ctl", "--gain", "2"];
        let o = Supervisor::new(&mut host, policy()).run(three(&argv, 2));
        let ctl = host.spawned(Role::Controller);
        assert_eq!(ctl.len(), 3, "the first and two restarts");
        for c in &ctl {
            assert_eq!(c.argv, argv.map(OsString::from).to_vec());
        }
        assert!(host.said("died (exit status 137); restarting it (1/2)"));
        assert!(host.said("died (exit status 137); restarting it (2/2)"));
        assert!(host.said("the flight goes on without it"));
        assert_eq!(
            host.archived,
            [(Role::Controller, 1), (Role::Controller, 2)]
        );
        assert_eq!(o.restarted[&Role::Controller], 2);
        // The planner did not end with the run: stopped after the grace period.
        assert!(host.said("planner-proc did not end with the run; stopping it"));
        assert_eq!(o.status, RunStatus::Failed);
        assert_eq!(o.ended["controller"], "killed by signal 9 (SIGKILL)");
    }

    #[test]
    fn a_restarted_planner_drops_exclusive() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 10);
        host.script(
            Role::Planner,
            &[
                Script::ready_then_exit(Duration::from_secs(1), Ended::Exited(1)),
                Script::ready_forever(),
            ],
        );
        host.script(Role::Controller, &[Script::ready_forever()]);
        let o = Supervisor::new(&mut host, policy()).run(three(&["controller-proc"], 3));
        let planners = host.spawned(Role::Planner);
        assert_eq!(planners.len(), 2);
        assert_eq!(planners[0].argv, ["planner-proc", "--exclusive"]);
        assert_eq!(planners[1].argv, ["planner-proc"]);
        // The survivors are stopped 5 s after the plant's end: a completed run.
        assert_eq!(o.status, RunStatus::Completed);
    }

    #[test]
    fn a_process_that_is_never_ready_times_out_and_the_run_fails() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 10);
        host.script(Role::Planner, &[Script::ready_forever()]);
        host.script(
            Role::Controller,
            &[Script {
                ready_after: None,
                exit_after: None,
            }],
        );
        let o = Supervisor::new(&mut host, policy()).run(three(&["controller-proc"], 3));
        assert_eq!(o.status, RunStatus::Failed);
        assert!(!o.flying, "no summary for a run that never flew");
        assert!(host.said("controller was not ready within 10 s"));
        assert!(host.spawned(Role::Plant).is_empty());
        // Everything started was stopped.
        assert!(host.children.iter().all(|c| c.ended.is_some()));
        assert!(host.now >= Duration::from_secs(10) && host.now < Duration::from_secs(11));
    }

    #[test]
    fn a_process_that_dies_before_it_is_ready_is_named() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 10);
        host.script(
            Role::Planner,
            &[Script {
                ready_after: None,
                exit_after: Some((Duration::from_millis(300), Ended::Exited(1))),
            }],
        );
        host.script(Role::Controller, &[Script::ready_forever()]);
        let o = Supervisor::new(&mut host, policy()).run(three(&["controller-proc"], 3));
        assert_eq!(o.status, RunStatus::Failed);
        assert!(host.said("planner-proc exited before it was ready (status 1)"));
        assert_eq!(host.tails, [Role::Planner]);
    }

    #[test]
    fn a_dead_plant_ends_the_run_with_status_1() {
        let mut host = FakeHost::default();
        host.script(
            Role::Plant,
            &[Script::ready_then_exit(
                Duration::from_secs(3),
                Ended::Signaled(9),
            )],
        );
        host.script(Role::Planner, &[Script::ready_forever()]);
        host.script(Role::Controller, &[Script::ready_forever()]);
        let o = Supervisor::new(&mut host, policy()).run(three(&["controller-proc"], 3));
        assert_eq!(o.status, RunStatus::Failed);
        assert_eq!(o.status.code(), 1);
        assert!(o.flying, "the summary is written");
        assert!(host.said("plant-proc failed (exit status 137); stopped the others"));
        assert_eq!(o.ended["plant"], "killed by signal 9 (SIGKILL)");
        assert_eq!(o.ended["controller"], "killed by signal 15 (SIGTERM)");
        // Nobody was restarted: the plant owns the clock.
        assert_eq!(host.spawned(Role::Plant).len(), 1);
        assert_eq!(host.spawned(Role::Controller).len(), 1);
    }

    #[test]
    fn a_signal_stops_everything_with_status_130() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 60);
        host.script(Role::Planner, &[Script::ready_forever()]);
        host.script(Role::Controller, &[Script::ready_forever()]);
        host.interrupt_at = Some(Duration::from_secs(2));
        let o = Supervisor::new(&mut host, policy()).run(three(&["controller-proc"], 3));
        assert_eq!(o.status, RunStatus::Stopped);
        assert!(host.children.iter().all(|c| c.ended.is_some()));
        assert!(
            host.spawned(Role::Controller).len() == 1,
            "no restart on a stop"
        );
    }

    #[test]
    fn a_bridge_that_lost_frames_makes_status_3() {
        let mut host = FakeHost::default();
        plant_ends_at(&mut host, 3);
        let ends = Script::ready_then_exit(Duration::from_millis(3100), Ended::Exited(3));
        host.script(Role::Bridge, &[ends]);
        host.script(Role::Planner, &[Script::ready_forever()]);
        host.script(Role::Controller, &[Script::ready_forever()]);
        let t = Duration::from_secs(10);
        let mut steps = vec![Step::Spawn(spec(Role::Bridge, &["quadsim-bridge"], 0))];
        steps.push(Step::Await {
            lines: vec!["bridge ready".into()],
            watch: vec![Role::Bridge],
            timeout: t,
            announce: false,
        });
        steps.extend(three(&["controller-proc"], 3));
        let o = Supervisor::new(&mut host, policy()).run(steps);
        assert_eq!(o.status, RunStatus::LogLoss);
        assert!(host.said("lost frames on the link"));
    }
}
