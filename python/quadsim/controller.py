"""A controller runtime for quadsim: joins a run exactly like controller-proc does, so that the
user writes only the control law.

    import quadsim

    class Hover(quadsim.Controller):
        def __init__(self, vehicle, scenario):
            self.m, self.g = vehicle.mass, vehicle.gravity
        def compute(self, state, reference):
            return (self.m * self.g, 0.0, 0.0, 0.0)   # u1..u4 of eq. (3)

    if __name__ == "__main__":
        quadsim.run(Hover)

``compute(state, reference)`` is called once per vehicle per tick with two :class:`State` /
:class:`Reference` objects whose fields are numpy float64 arrays (read-only by contract: the
runtime refills them in place every tick; copy what you keep). It returns the command's
``u = (u1, u2, u3, u4)`` of eq. (3) (u1 = sum F_i [N], u2 = F3 - F1 [N], u3 = F2 - F4 [N],
u4 = c (F1 - F2 + F3 - F4) [N m]; the torques are (l u3, l u2, u4)) as any sequence of 4
numbers, or ``(u, saturation)`` with a bit set of ``contract.SATURATION_*``.

The fleet form, one call per tick for every vehicle (numpy over the fleet axis):

    class HoverFleet(quadsim.FleetController):
        def __init__(self, vehicles, scenario):
            self.mg = np.array([v.mass * v.gravity for v in vehicles])
        def compute_fleet(self, states, reference, out):
            out.u[:, 0] = self.mg          # out.u: (N, 4), the loaned command sample itself
            out.u[:, 1:] = 0.0

``states`` (:class:`FleetState`) holds read-only (N, 3) views of the received sample itself
(zero copy), ``reference`` (:class:`FleetReference`) (N, 3) views, ``out``
(:class:`FleetCommand`) writable views of the loaned command sample.

What the runtime does (controller-proc's run_loop.rs and node.rs, over the same services):
the start-up handshake (planner present, the first window of references, readiness line),
one command per state sample (the newest; older ones are counted as skipped), the contract
version and fleet size of every received sample checked, references asked ahead of time in
the windows of ControllerNode, a hover where the reference of the tick is missing, the
timestamps the plant's miss attribution needs, the end of the run, the plant's liveness, and
controller.json with the latency histograms.
"""

import argparse
import ctypes
import gc
import json
import math
import os
import resource
import signal
import sys
import time

import numpy as np
import iceoryx2 as iox2

from . import contract as c
from .histogram import Latency
from .scenario import Scenario, ScenarioError

#: Reference ring, ticks (a power of two above twice the largest planner lead).
RING = 4096
#: Lockstep: the planner must publish the reference a state needs within this time, s.
PLANNER_TIMEOUT_S = 5.0
#: Without a state this long, the plant's node is looked up in the registry, s.
STATE_TIMEOUT_S = 0.020
#: Commands before the steady state begins (the report's steady_* fields), as controller-proc.
WARMUP = 1000
#: Samples the command publisher may loan at once (controller-proc's ipc::publisher).
MAX_LOANED = 2
#: References taken from the subscriber per tick once the command is out (spreads a window's
#: burst over ticks; the reference of the tick itself is always taken before answering).
REFS_PER_TICK = 16

NAME = "controller"  # the iceoryx2 node name the plant's watchdog looks for
#: What iceoryx2's ports raise in flight (their str is the Rust error variant).
IOX2_ERRORS = (iox2.ReceiveError, iox2.LoanError, iox2.SendError, iox2.NotifierNotifyError,
               iox2.ListenerWaitError)


class RunError(Exception):
    """The run cannot go on; the message says why and what to do."""


class Controller:
    """Base class of a control law. One instance per vehicle, built with that vehicle's
    :class:`quadsim.scenario.Vehicle` parameters and the :class:`Scenario`."""

    def __init__(self, vehicle, scenario):
        self.vehicle = vehicle
        self.scenario = scenario

    def compute(self, state, reference):
        """The command for ``state`` tracking ``reference``: u (4 numbers) or (u, saturation)."""
        raise NotImplementedError("a controller defines compute(state, reference)")


def _dtype(struct):
    """The numpy dtype of a contract ctypes.Structure (same layout, checked)."""
    dt = np.dtype(struct)
    if dt.itemsize != ctypes.sizeof(struct):
        raise RuntimeError(f"numpy's layout of {struct.__name__} ({dt.itemsize} B) differs from ctypes' ({ctypes.sizeof(struct)} B)")
    return dt


STATE_DT = _dtype(c.VehicleState)
COMMAND_DT = _dtype(c.ActuatorCommand)
REFERENCE_DT = _dtype(c.ReferenceSample)
REQUEST_DT = _dtype(c.ReferenceRequest)


class State:
    """One vehicle's state of the tick, as numpy views into the runtime's buffer: ``position``,
    ``velocity`` (earth frame, z up, m, m/s), ``euler`` (phi, theta, psi; ZYX, rad),
    ``body_rates`` (p, q, r; body frame, rad/s), ``rotor_speeds`` (rad/s); ``seq`` (tick k),
    ``t`` (s), ``vehicle`` (index)."""

    __slots__ = ("position", "velocity", "euler", "body_rates", "rotor_speeds", "seq", "t", "vehicle")

    def __init__(self, row, i):
        self.position = row["position"]
        self.velocity = row["velocity"]
        self.euler = row["euler"]
        self.body_rates = row["body_rates"]
        self.rotor_speeds = row["rotor_speeds"]
        self.seq = 0
        self.t = 0.0
        self.vehicle = i


class Reference:
    """The reference of the tick for one vehicle (its lane offset added): ``position``,
    ``velocity``, ``acceleration``, ``jerk``, ``snap`` (3 each, SI), ``psi`` = (psi, psi_dot,
    psi_ddot); ``held`` is True when the tick's reference is missing and the runtime asks for a
    hover (at the last reference position, or where the vehicle is before the first one)."""

    __slots__ = ("position", "velocity", "acceleration", "jerk", "snap", "psi", "held")

    def __init__(self, row):
        for f in ("position", "velocity", "acceleration", "jerk", "snap", "psi"):
            setattr(self, f, row[f])
        self.held = False


class FleetController:
    """Base class of a vectorised control law: one instance for the whole fleet, built with the
    list of the vehicles' :class:`quadsim.scenario.Vehicle` parameters and the :class:`Scenario`.
    ``compute_fleet(states, reference, out)`` is called once per tick for every vehicle at once
    (see :class:`FleetState`, :class:`FleetReference`, :class:`FleetCommand`)."""

    #: The runtime builds one instance for the fleet (``factory(vehicles, scenario)``), not one per vehicle.
    FLEET = True

    def __init__(self, vehicles, scenario):
        self.vehicles = vehicles
        self.scenario = scenario

    def compute_fleet(self, states, reference, out):
        """Writes the fleet's commands into ``out.u`` (N, 4) (and ``out.saturation`` (N,), zeroed
        before the call) and returns None; or returns ``u`` ((N, 4)) or ``(u, saturation)``."""
        raise NotImplementedError("a fleet controller defines compute_fleet(states, reference, out)")


class FleetState:
    """The fleet's states of the tick, as read-only numpy views of the received iceoryx2
    sample itself (zero copy; valid during the call only: copy what you keep): ``position``,
    ``velocity``, ``euler``, ``body_rates`` (N, 3 each), ``rotor_speeds`` (N, 4), ``array`` (the
    whole (N,) structured array, headers included); ``seq`` (tick k), ``t`` (s), ``index``
    (0..N-1); ``valid`` (N,) bool: the vehicle's state is finite (the runtime replaces the
    commands of the others by NaN, which the plant refuses for that vehicle alone) and
    ``all_valid``."""

    __slots__ = ("array", "position", "velocity", "euler", "body_rates", "rotor_speeds", "seq", "t",
                 "index", "valid", "all_valid")

    def __init__(self, array, index, valid):
        self.array = array
        self.position = array["position"]
        self.velocity = array["velocity"]
        self.euler = array["euler"]
        self.body_rates = array["body_rates"]
        self.rotor_speeds = array["rotor_speeds"]
        self.seq = 0
        self.t = 0.0
        self.index = index
        self.valid = valid
        self.all_valid = True


class FleetReference:
    """The references of the tick for the fleet, each vehicle's lane offset added: ``position``,
    ``velocity``, ``acceleration``, ``jerk``, ``snap`` (N, 3), ``psi`` (N, 3: psi, psi_dot,
    psi_ddot), numpy views the runtime refills in place; ``held`` as :class:`Reference`'s."""

    __slots__ = ("position", "velocity", "acceleration", "jerk", "snap", "psi", "held")

    def __init__(self, array):
        for f in ("position", "velocity", "acceleration", "jerk", "snap", "psi"):
            setattr(self, f, array[f])
        self.held = False


class FleetCommand:
    """Where ``compute_fleet`` writes: ``u`` (N, 4) float64 (u1..u4 of eq. (3) per vehicle) and
    ``saturation`` (N,) uint32 (``contract.SATURATION_*`` bits, zeroed before the call), views
    of the loaned command sample itself, published as written (zero copy)."""

    __slots__ = ("u", "saturation")

    def __init__(self, array):
        self.u = array["u"]
        self.saturation = array["saturation"]


def is_fleet_factory(factory):
    """True when ``factory`` builds one law for the fleet (``factory(vehicles, scenario)``): a
    :class:`FleetController` subclass, or any callable whose ``FLEET`` attribute is true."""
    return bool(getattr(factory, "FLEET", False))


def _array_at(address, dtype, n, writeable):
    """An (n,) numpy array of ``dtype`` over the memory at ``address`` (no copy, no ownership)."""
    raw = (ctypes.c_char * (n * dtype.itemsize)).from_address(address)
    a = np.frombuffer(raw, dtype=dtype, count=n)
    if not writeable:
        a.flags.writeable = False
    return a


class _StateViews:
    """Views of one state sample's memory (the runtime's buffer, or a received sample's chunk
    in shared memory, mapped read-only), made once per address."""

    __slots__ = ("array", "hdr0", "seq", "version", "vehicle", "vehicles", "floats", "position", "euler", "fleet")

    def __init__(self, array, address, index, valid):
        n = len(array)
        self.array = array
        self.hdr0 = c.Header.from_address(address)  # vehicle 0's header, read as Python ints
        h = array["header"]
        self.seq, self.version, self.vehicle, self.vehicles = h["seq"], h["version"], h["vehicle"], h["vehicles"]
        self.floats = array.view(np.uint8).reshape(n, STATE_DT.itemsize)[:, 40:].view(np.float64)
        self.position, self.euler = array["position"], array["euler"]
        self.fleet = FleetState(array, index, valid)


class _CommandViews:
    """Views of one command chunk (the runtime's buffer, or a loaned sample's memory)."""

    __slots__ = ("array", "seq", "sim_time_ns", "publish_time_ns", "flags", "state_seq", "received_ns",
                 "cpu_ns", "u", "saturation", "ref_position", "ref_psi", "out")

    def __init__(self, array, version):
        n = len(array)
        # Every field, once: the per-tick ones are rewritten every tick, the others never change
        # (nobody else writes into this publisher's chunks).
        array.view(np.uint8).fill(0)
        h = array["header"]
        h["version"] = version
        h["vehicle"] = np.arange(n, dtype=np.uint32)
        h["vehicles"] = n
        self.array = array
        self.seq, self.sim_time_ns, self.publish_time_ns, self.flags = (
            h["seq"], h["sim_time_ns"], h["publish_time_ns"], h["flags"])
        self.state_seq, self.received_ns, self.cpu_ns = (
            array["state_seq"], array["state_received_ns"], array["compute_cpu_ns"])
        self.u, self.saturation = array["u"], array["saturation"]
        ref = array["reference"]
        self.ref_position, self.ref_psi = ref[:, 0:3], ref[:, 3]
        self.out = FleetCommand(array)


#: Views cached for at most this many chunk addresses per service (the publishers' pools are
#: far smaller; more means remapped segments: the cache starts over).
VIEW_CACHE = 256


def parse_args(argv=None, prog=None):
    """controller-proc's options (runtime::cli::CommonArgs and its own) that matter here."""
    p = argparse.ArgumentParser(
        prog=prog,
        description="A quadsim controller in Python: joins a run like controller-proc (same options).",
        allow_abbrev=False,
    )
    p.add_argument("--config", metavar="FILE", help="scenario file (TOML); the paper's scenario when omitted")
    p.add_argument("--prefix", metavar="PREFIX", default=c.DEFAULT_PREFIX, help="iceoryx2 prefix of the run")
    p.add_argument("--out", metavar="DIR", default="runs/latest", help="output folder for controller.json and the histograms")
    p.add_argument("--ready-file", metavar="PATH", help="readiness file (a FIFO of the launch script)")
    p.add_argument("--core", metavar="CPU", type=int, help="pin the loop thread to this CPU")
    p.add_argument("--fifo", metavar="PRIO", type=int, help="SCHED_FIFO with this priority (1-99); a refusal is a warning")
    p.add_argument("--mlock", metavar="MODE", nargs="?", const="all", default="off",
                   help="lock memory with mlockall: all (the default without a value), on-fault or off")
    p.add_argument("--duration", metavar="SECONDS", type=float, help="overrides run.duration")
    p.add_argument("--vehicles", metavar="N", type=int, help="overrides fleet.vehicles")
    p.add_argument("--lockstep", action="store_true", help="lockstep run (no sample lost; the plant waits for each command)")
    p.add_argument("--helper-core", metavar="CPU", type=int,
                   help="accepted for controller-proc compatibility; this runtime computes on one thread")
    p.add_argument("--estimator", action="store_true",
                   help="fly on the estimate: the states come from estimator-proc (the scenario's [sensors] must be enabled)")
    p.add_argument("--contract-version", metavar="N", type=int, help=argparse.SUPPRESS)
    p.add_argument("--startup-timeout", metavar="SECONDS", type=float, default=10.0,
                   help="seconds to wait for the planner's first reference")
    p.add_argument("--poll-us", metavar="US", type=int, default=0,
                   help="busy-poll for a state this many microseconds before blocking (0: event wake-ups only)")
    p.add_argument("--wait-for-plant", action="store_true", help="when the plant dies, wait for a new one")
    p.add_argument("--plant-timeout", metavar="SECONDS", type=float, default=30.0,
                   help="seconds without any state before concluding the plant is gone")
    # Testing: the process kills itself (SIGKILL, like a crash) at the first state >= K it
    # answers, when it joined the run before tick K (a restarted one, joining later, flies on).
    p.add_argument("--die-at-tick", metavar="K", type=int, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.fifo is not None and not 1 <= a.fifo <= 99:
        p.error(f"argument --fifo: {a.fifo} is not a priority: use 1 to 99")
    if a.mlock not in ("all", "on-fault", "off"):
        p.error(f"argument --mlock: '{a.mlock}' is not a mode: use all, on-fault or off")
    cpus = os.cpu_count() or 1
    for flag, v in (("--core", a.core), ("--helper-core", a.helper_core)):
        if v is not None and not 0 <= v < cpus:
            p.error(f"argument {flag}: {v}: this machine has CPUs 0..{cpus - 1}")
    if a.poll_us < 0:
        p.error(f"argument --poll-us: {a.poll_us} is not a number of microseconds >= 0")
    for flag, v in (("--startup-timeout", a.startup_timeout), ("--plant-timeout", a.plant_timeout)):
        if not (math.isfinite(v) and v > 0):
            p.error(f"argument {flag}: {v} is not a number of seconds > 0")
    if a.contract_version is not None and not 0 <= a.contract_version < 2**32:
        p.error(f"argument --contract-version: {a.contract_version} is not a u32")
    ok = 1 <= len(a.prefix) <= 32 and all(ch.isascii() and (ch.isalnum() or ch in "_-") for ch in a.prefix)
    if not ok:
        p.error(f"argument --prefix: run prefix {a.prefix!r} is invalid: use 1 to 32 characters from [A-Za-z0-9_-]")
    return a


# ---- real-time settings (runtime::realtime::apply) ----------------------------------------

_libc = ctypes.CDLL(None, use_errno=True)
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_PR_SET_TIMERSLACK = 29


def apply_realtime(args):
    """Affinity, SCHED_FIFO, mlockall and a 1 ns timer slack for this (the loop's) thread;
    each refusal is a warning, as controller-proc's."""
    warnings = []
    _libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(1), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))
    if args.core is not None:
        try:
            os.sched_setaffinity(0, {args.core})
        except OSError as e:
            warnings.append(f"pinning to CPU {args.core} refused: {e.strerror}")
    if args.fifo is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
        except OSError as e:
            warnings.append(f"SCHED_FIFO priority {args.fifo} refused: {e.strerror} (needs root or CAP_SYS_NICE)")
    if args.mlock != "off":
        flags = _MCL_CURRENT | _MCL_FUTURE | (_MCL_ONFAULT if args.mlock == "on-fault" else 0)
        if _libc.mlockall(flags) != 0:
            err = ctypes.get_errno()
            warnings.append(f"mlockall ({args.mlock}) refused: {os.strerror(err)}")
    return warnings


# ---- iceoryx2 wiring (runtime::ipc) -------------------------------------------------------

def _kind(e):
    """iceoryx2's error variant name (its exceptions' str is the Rust variant)."""
    return str(e).split("(")[0].strip()


class Ports:
    """The controller's ports, opened (or created) with runtime::ipc's QoS."""

    def __init__(self, args, vehicles, lead, estimate=False):
        self.args = args
        self.vehicles = vehicles
        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new(args.prefix)
        # Applies to the services this process creates: lockstep's never overflow.
        cfg.defaults.publish_subscribe.enable_safe_overflow = not args.lockstep
        self.cfg = cfg
        try:
            self.node = (iox2.NodeBuilder.new().config(cfg).name(iox2.NodeName.new(NAME))
                         .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                         .create(iox2.ServiceType.Ipc))
        except Exception as e:  # iceoryx2 raises its own classes; named in the message
            raise RunError(f"creating node {NAME}: {type(e).__name__}: {e}") from None
        n = vehicles
        command_buf = c.buffer_for(c.COMMAND_BUFFER, n, ctypes.sizeof(c.ActuatorCommand))
        # The states flown on: the plant's, or the estimator's estimates (the same samples).
        if estimate:
            state_service, state_event = c.SERVICE_ESTIMATE, c.SERVICE_ESTIMATE_EVENT
            state_buf = c.buffer_for(c.SENSOR_BUFFER, n, ctypes.sizeof(c.VehicleState))
        else:
            state_service, state_event = c.SERVICE_STATE, c.SERVICE_STATE_EVENT
            state_buf = c.buffer_for(c.STATE_BUFFER, n, ctypes.sizeof(c.VehicleState))
        self.states = self._pubsub(state_service, c.VehicleState, state_buf).subscriber_builder().buffer_size(state_buf).create()
        self.state_event = self._event(state_event).listener_builder().create()
        self.commands = self._publisher(c.SERVICE_COMMAND, c.ActuatorCommand, command_buf, n)
        self.command_event = self._event(c.SERVICE_COMMAND_EVENT).notifier_builder().create()
        self.references = (self._pubsub(c.SERVICE_REFERENCE, c.ReferenceSample, c.REFERENCE_BUFFER)
                           .subscriber_builder().buffer_size(min(2 * lead + 64, c.REFERENCE_BUFFER)).create())
        self.reference_event = self._event(c.SERVICE_REFERENCE_EVENT).listener_builder().create()
        self.request_service = self._pubsub(c.SERVICE_REFERENCE_REQUEST, c.ReferenceRequest, c.REQUEST_BUFFER)
        self.requests = self._publisher(c.SERVICE_REFERENCE_REQUEST, c.ReferenceRequest, c.REQUEST_BUFFER, 1,
                                        factory=self.request_service)
        self.request_event = self._event(c.SERVICE_REFERENCE_REQUEST_EVENT).notifier_builder().create()
        self.loans = 0

    def _verifier(self):
        return iox2.AttributeVerifier.new().require(
            iox2.AttributeKey.new(c.ATTRIBUTE_VEHICLES), iox2.AttributeValue.new(str(self.vehicles)))

    def _pubsub(self, name, t, buffer):
        try:
            return (self.node.service_builder(iox2.ServiceName.new(name))
                    .publish_subscribe(iox2.Slice[t])
                    .subscriber_max_buffer_size(buffer)
                    .subscriber_max_borrowed_samples(c.MAX_BORROWED_SAMPLES)
                    .history_size(0)
                    .max_publishers(c.MAX_PUBLISHERS)
                    .max_subscribers(c.MAX_SUBSCRIBERS)
                    .max_nodes(c.MAX_NODES)
                    .open_or_create_with_attributes(self._verifier()))
        except iox2.PublishSubscribeOpenOrCreateError as e:
            kind = _kind(e)
            if "IncompatibleTypes" in kind:
                raise RunError(
                    f"service {name} exists with an incompatible sample layout: a peer was built from a "
                    f"different contract version (this controller: v{c.CONTRACT_VERSION}); rebuild all the "
                    f"binaries from one checkout and reinstall the quadsim Python package") from None
            if "IncompatibleAttributes" in kind:
                raise RunError(
                    f"service {name} was created for a fleet of {self._fleet_of(name, t)} vehicles, this "
                    f"process is sized for {self.vehicles}; give every process of the run the same [fleet] vehicles") from None
            raise RunError(f"opening service {name}: {kind}") from None

    def _fleet_of(self, name, t):
        try:
            svc = self.node.service_builder(iox2.ServiceName.new(name)).publish_subscribe(iox2.Slice[t]).open()
            vals = svc.attributes.key_values(iox2.AttributeKey.new(c.ATTRIBUTE_VEHICLES))
            return vals[0].to_string() if vals else "?"
        except iox2.PublishSubscribeOpenError:
            return "?"

    def _event(self, name):
        try:
            return (self.node.service_builder(iox2.ServiceName.new(name)).event()
                    .max_listeners(c.EVENT_MAX_LISTENERS)
                    .max_notifiers(c.EVENT_MAX_NOTIFIERS)
                    .max_nodes(c.MAX_NODES)
                    .open_or_create())
        except iox2.EventOpenOrCreateError as e:
            raise RunError(f"opening event service {name}: {_kind(e)}") from None

    def _publisher(self, name, t, buffer, max_entries, factory=None):
        factory = factory or self._pubsub(name, t, buffer)
        # Lockstep: wait for room (nothing lost). The Python binding has no backpressure handler,
        # so unlike controller-proc this waits without the 5 s limit.
        strategy = (iox2.BackpressureStrategy.RetryUntilDelivered if self.args.lockstep
                    else iox2.BackpressureStrategy.DiscardData)
        try:
            return (factory.publisher_builder().initial_max_slice_len(max(max_entries, 1))
                    .max_loaned_samples(MAX_LOANED).backpressure_strategy(strategy).create())
        except iox2.PublisherCreateError as e:
            raise RunError(f"publisher on {name}: {_kind(e)}") from None

    def planner_subscribed(self):
        return self.request_service.dynamic_config.number_of_subscribers > 0

    def send(self, publisher, notifier, buf, n, size):
        """Publishes n entries of buf (a numpy array) as one sample, then wakes the subscribers."""
        self.send_bytes(publisher, notifier, buf.ctypes.data, n, n * size)

    def send_bytes(self, publisher, notifier, address, n, nbytes):
        """Publishes the n entries (nbytes) at ``address`` as one sample (one memmove into the
        loan), then wakes the subscribers."""
        sample = publisher.loan_slice_uninit(n)
        ctypes.memmove(sample.payload_ptr, address, nbytes)
        sample.assume_init().send()
        self.loans += 1
        notifier.notify()

    def peer(self, name):
        """'alive', 'dead' or 'absent': the node called ``name`` in the run's registry (a
        directory scan: never on the per-tick path)."""
        alive = dead = False
        for state in iox2.Node.list(iox2.ServiceType.Ipc, self.cfg):
            view = _node_view(state)
            if view is None:
                continue
            details = view.details
            if details is None or details.name.as_str() != name:
                continue
            if isinstance(state, iox2.NodeState.Alive):
                alive = True
            elif isinstance(state, iox2.NodeState.Dead):
                dead = True
                try:
                    view.try_remove_stale_resources()
                except Exception as e:  # the registry changed under us: the next look sees it
                    print(f"controller: note: removing the dead node {name}'s resources: {e}", file=sys.stderr)
        return "alive" if alive else ("dead" if dead else "absent")


def _node_view(state):
    """The view of a NodeState (Alive and Dead carry one; the others none)."""
    for cls in (iox2.NodeState.Alive, iox2.NodeState.Dead):
        if isinstance(state, cls):
            return state[0] if hasattr(state, "__getitem__") else state.view
    return None


# ---- the loop -----------------------------------------------------------------------------

class Terminate:
    """SIGINT/SIGTERM set a flag; the loop looks at it at least every 20 ms."""

    requested = False

    @classmethod
    def install(cls):
        def handler(signum, frame):
            cls.requested = True
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)


class Runtime:
    """The controller process around one control law per vehicle."""

    def __init__(self, factory, args):
        self.args = args
        self.scenario = Scenario(args.config, args.duration, args.vehicles, args.estimator)
        n = self.scenario.vehicles
        self.n = n
        self.lead = self.scenario.lead_ticks
        self.version = c.CONTRACT_VERSION if args.contract_version is None else args.contract_version
        self.vehicles = [self.scenario.vehicle_params(i) for i in range(n)]
        # The form the factory provides: one law per vehicle, or one for the fleet.
        self.fleet_form = is_fleet_factory(factory)
        if self.fleet_form:
            law = factory(self.vehicles, self.scenario)
            if not callable(getattr(law, "compute_fleet", None)):
                raise RunError(f"the fleet controller ({type(law).__name__}) has no compute_fleet(states, reference, out) method")
            self.laws = [law]
        else:
            self.laws = [factory(v, self.scenario) for v in self.vehicles]
            for i, law in enumerate(self.laws):
                if not callable(getattr(law, "compute", None)):
                    raise RunError(f"the controller of vehicle {i} ({type(law).__name__}) has no compute(state, reference) method")
        self.offsets = np.array(self.scenario.offsets, dtype=np.float64).reshape(n, 3)
        self.has_offsets = bool(np.any(self.offsets != 0.0))
        # Buffers, allocated once: the fleet's state, its commands, the reference ring.
        # The per-vehicle form copies each state sample into state_buf (one memmove) and its
        # commands from cmd_buf into the loan (one memmove); the fleet form reads the received
        # sample and writes the loaned one in place (views made once per chunk address).
        self.index = np.arange(n, dtype=np.uint32)
        self.finite = np.zeros((n, 16), dtype=bool)
        self.finite_rows = np.ones(n, dtype=bool)
        self.invalid_rows = np.zeros((n, 1), dtype=bool)
        self.mismatch = np.zeros(n, dtype=bool)
        self.mismatch2 = np.zeros(n, dtype=bool)
        self.state_buf = np.zeros(n, dtype=STATE_DT)
        self.state_views = _StateViews(self.state_buf, self.state_buf.ctypes.data, self.index, self.finite_rows)
        self.states = [State(self.state_buf[i], i) for i in range(n)]
        self.cmd_buf = np.zeros(n, dtype=COMMAND_DT)
        self.cmd_views = _CommandViews(self.cmd_buf, self.version)
        self.state_cache = {}
        self.command_cache = {}
        self.ring = np.zeros(RING, dtype=REFERENCE_DT)
        self.ring_seq = self.ring["header"]["seq"]
        self.ring_time = self.ring["header"]["sim_time_ns"]
        self.ring_seq[:] = np.iinfo(np.uint64).max
        self.ring_addr = self.ring.ctypes.data
        self.ref_buf = np.zeros(n, dtype=REFERENCE_DT)
        self.refs = [Reference(self.ref_buf[i]) for i in range(n)]
        self.fleet_ref = FleetReference(self.ref_buf)
        self.last_ref = np.zeros(1, dtype=REFERENCE_DT)
        self.req_buf = np.zeros(1, dtype=REQUEST_DT)
        self.req_hdr = self.req_buf["header"]
        self.incoming_ref = np.zeros(1, dtype=REFERENCE_DT)
        self.incoming_floats = self.incoming_ref.view(np.uint8)[40:].view(np.float64)
        # Counters (controller-proc's node::Counts).
        self.counts = dict(
            states_received=0, state_gaps=0, states_skipped=0, states_rejected=0,
            vehicle_states_rejected=0, commands_computed=0, commands_sent=0,
            fault_dropped_commands=0, fault_poisoned_commands=0, held_references=0,
            rejected_references=0, saturated_commands=0)
        self.expected = None
        self.tracking = False
        self.requested = 0
        self.asked_from = None
        self.wake = Latency("controller_wake")
        self.compute_h = Latency("controller_compute")
        self.compute_cpu = Latency("controller_compute_cpu")
        self.steady = None
        self.held_sample = None
        self.warnings = []
        self.planner_gone_reported = False
        self.planner_checked_ns = 0

    # -- references ------------------------------------------------------------------------

    def has_reference(self, k):
        return self.ring_seq[k % RING] == k

    def take_references(self, limit=None):
        """Moves received references into the ring (each checked; a non-finite one counted).
        ``limit``: at most this many samples (None: all there are)."""
        sub = self.ports.references
        taken = 0
        size = REFERENCE_DT.itemsize
        incoming = self.incoming_ref.ctypes.data
        floats = self.incoming_floats
        while limit is None or taken < limit:
            sample = sub.receive()
            if sample is None:
                break
            entries = sample.header.number_of_elements
            ptr = sample.payload_ptr
            for j in range(entries):
                h = c.Header.from_address(ptr + j * size)
                self.check_contract(h.version, h.vehicles, "the planner")
                k = h.seq
                ctypes.memmove(incoming, ptr + j * size, size)
                if np.isfinite(floats).all():
                    ctypes.memmove(self.ring_addr + (k % RING) * size, incoming, size)
                else:
                    self.counts["rejected_references"] += 1
            sample.delete()
            taken += 1
        return taken

    def request(self, frm, horizon, flags=0):
        h = self.req_hdr
        h["seq"] = 0
        h["sim_time_ns"] = 0
        h["flags"] = flags
        h["version"] = self.version
        h["vehicle"] = 0
        h["vehicles"] = self.n
        h["publish_time_ns"] = time.monotonic_ns()
        self.req_buf["from_"] = frm
        self.req_buf["horizon"] = horizon
        self.ports.send(self.ports.requests, self.ports.request_event, self.req_buf, 1, REQUEST_DT.itemsize)

    def reference_request(self, k):
        """ControllerNode::reference_request: a window from k when its reference is neither
        here nor asked for."""
        a = self.asked_from
        if not self.has_reference(k) and (a is None or a > k or k >= a + self.lead):
            self.asked_from = k
            self.requested = k + self.lead
            self.request(k, self.requested)

    def wait_for_references(self, ready, timeout_s):
        """Takes references until ready() or the timeout (or termination): True when ready."""
        since = time.monotonic()
        while True:
            self.take_references()
            if ready():
                return True
            if Terminate.requested or time.monotonic() - since > timeout_s:
                return False
            self.ports.reference_event.timed_wait(iox2.Duration.from_millis(10))

    # -- contract ----------------------------------------------------------------------------

    def check_contract(self, version, vehicles, peer):
        """runtime::inbox::check_contract's refusal, in its wording."""
        if version != c.CONTRACT_VERSION:
            raise RunError(f"{peer} sent a sample of contract v{version}, this controller has "
                           f"v{c.CONTRACT_VERSION}; rebuild all the binaries from one checkout")
        if vehicles != self.n:
            raise RunError(f"{peer} is sized for a fleet of {vehicles} vehicles, this controller for "
                           f"{self.n}; give every process of the run the same [fleet] vehicles")

    # -- start-up ----------------------------------------------------------------------------

    def start(self):
        args = self.args
        self.ports = Ports(args, self.n, self.lead, self.scenario.flies_on_estimate)
        t0 = time.monotonic()
        while not self.ports.planner_subscribed():
            if Terminate.requested:
                return False
            if time.monotonic() - t0 > args.startup_timeout:
                raise RunError(f"no planner after {args.startup_timeout:g} s: start planner-proc with "
                               f"--prefix {args.prefix} first (or use ./launch.sh)")
            time.sleep(0.001)
        self.requested = self.lead
        self.request(0, self.lead)
        t0 = time.monotonic()
        next_look = t0 + 0.1
        while True:
            self.take_references()
            if self.tracking_ready():
                break
            if Terminate.requested:
                return False
            now = time.monotonic()
            if now - t0 > args.startup_timeout:
                raise RunError(f"the planner did not publish the first reference within {args.startup_timeout:g} s")
            if now >= next_look:
                next_look = now + 0.1
                if self.ports.peer("planner") != "alive":
                    raise RunError("the planner is gone while this controller waited for its first reference "
                                   "(did it refuse the request? see planner.log)")
            self.ports.reference_event.timed_wait(iox2.Duration.from_millis(10))
        self.warnings = apply_realtime(args)
        if args.helper_core is not None:
            self.warnings.append(f"--helper-core {args.helper_core}: this runtime computes every vehicle on the loop's thread")
        for w in self.warnings:
            print(f"controller: warning: {w}", file=sys.stderr)
        if args.ready_file:
            with open(args.ready_file, "w") as f:
                f.write("controller ready\n")
        return True

    def tracking_ready(self):
        return bool(np.any(self.ring_seq != np.iinfo(np.uint64).max))

    def _state_views_at(self, address):
        """The views of the state chunk at ``address`` (a received sample, read-only)."""
        cache = self.state_cache
        if len(cache) >= VIEW_CACHE:
            cache.clear()
        v = _StateViews(_array_at(address, STATE_DT, self.n, False), address, self.index, self.finite_rows)
        cache[address] = v
        return v

    def _command_views_at(self, address):
        """The views of the loaned command chunk at ``address``, its constant fields written."""
        cache = self.command_cache
        if len(cache) >= VIEW_CACHE:
            cache.clear()
        v = _CommandViews(_array_at(address, COMMAND_DT, self.n, True), self.version)
        cache[address] = v
        return v

    def state_accepted(self, v):
        """Checks a state sample of N entries (views ``v``): another contract or fleet raises;
        False when its entries are not vehicles 0..N-1 of one tick (refused, counted)."""
        n = self.n
        h = v.hdr0
        if n == 1:
            self.check_contract(h.version, h.vehicles, "the plant")
            return True
        bad, bad2 = self.mismatch, self.mismatch2
        np.not_equal(v.version, c.CONTRACT_VERSION, out=bad)
        np.not_equal(v.vehicles, n, out=bad2)
        np.logical_or(bad, bad2, out=bad)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            self.check_contract(int(v.version[j]), int(v.vehicles[j]), "the plant")
        np.not_equal(v.vehicle, self.index, out=bad)
        np.not_equal(v.seq, h.seq, out=bad2)
        np.logical_or(bad, bad2, out=bad)
        return not bad.any()

    # -- the tick ----------------------------------------------------------------------------

    def loop(self):
        """Answers states until the end of the run: 'end of run', 'interrupted' or 'the plant is gone'."""
        try:
            return self._loop()
        finally:
            # A state sample held over the compute goes back (the fleet form's zero copy).
            if self.held_sample is not None:
                self.held_sample.delete()
                self.held_sample = None

    def _loop(self):
        args = self.args
        ports = self.ports
        sub = ports.states
        listener = ports.state_event
        publisher, notifier = ports.commands, ports.command_event
        timeout = iox2.Duration.from_secs_f64(STATE_TIMEOUT_S)
        poll_ns = args.poll_us * 1000
        n = self.n
        fleet_form = self.fleet_form
        state_bytes = n * STATE_DT.itemsize
        cmd_bytes = n * COMMAND_DT.itemsize
        ref_size = REFERENCE_DT.itemsize
        buf_addr = self.state_buf.ctypes.data
        cmd_addr = self.cmd_buf.ctypes.data
        buf_views = self.state_views
        state_cache, command_cache = self.state_cache, self.command_cache
        counts = self.counts
        states, refs = self.states, self.refs
        computes = [law.compute for law in self.laws] if not fleet_form else None
        compute_fleet = self.laws[0].compute_fleet if fleet_form else None
        fleet_ref = self.fleet_ref
        cv = self.cmd_views
        finite, finite_rows, invalid_rows = self.finite, self.finite_rows, self.invalid_rows
        rows_all_valid = True
        ring_seq, ring_time = self.ring_seq, self.ring_time
        ring_addr = self.ring_addr
        offsets, has_offsets = self.offsets, self.has_offsets
        # The reference views, made once.
        ref_buf = self.ref_buf
        ref_addr = ref_buf.ctypes.data
        ref_all = ref_buf.view(np.uint8)
        ref_pos, ref_psi0 = ref_buf["position"], ref_buf["psi"][:, 0]
        ref_rows = ref_all.reshape(n, ref_size)
        ref_row0, ref_rest = ref_rows[0:1], ref_rows[1:]  # vehicle 0's row, broadcast to the others
        last_ref = self.last_ref
        last_ref_addr = last_ref.ctypes.data
        last_pos, last_psi = last_ref["position"], last_ref["psi"]
        memmove = ctypes.memmove
        monotonic_ns, thread_ns = time.monotonic_ns, time.thread_time_ns
        nan = math.nan
        last_state_ns = monotonic_ns()
        die_at = args.die_at_tick
        first_seen = None
        while True:
            # Busy-poll first (no syscall) when asked, then block on the event.
            polled = False
            if poll_ns:
                end = monotonic_ns() + poll_ns
                while not sub.has_samples():
                    if monotonic_ns() >= end:
                        break
                else:
                    polled = True
            if not polled and not sub.has_samples():
                listener.timed_wait(timeout)
            t_wake = monotonic_ns()
            if Terminate.requested:
                return "interrupted"
            if not polled:
                listener.try_wait()
            # Every state sample received: checked; the newest answered (the per-vehicle form:
            # copied into the buffer; the fleet form: held, read where it arrived).
            got = 0
            v = None
            while True:
                sample = sub.receive()
                if sample is None:
                    break
                entries = sample.header.number_of_elements
                if entries != n:
                    # Check what the entries say first: another contract or fleet is an error.
                    first = c.Header.from_address(sample.payload_ptr)
                    self.check_contract(first.version, first.vehicles, "the plant")
                    counts["states_received"] += 1
                    counts["states_rejected"] += 1
                    sample.delete()
                    self.release_held()
                    got = 0  # the newest sample is not this fleet's: nothing to answer
                    continue
                if fleet_form:
                    address = sample.payload_ptr
                    v = state_cache.get(address)
                    if v is None:
                        v = self._state_views_at(address)
                else:
                    memmove(buf_addr, sample.payload_ptr, state_bytes)
                    sample.delete()
                    v = buf_views
                counts["states_received"] += 1
                if not self.state_accepted(v):
                    counts["states_rejected"] += 1
                    if fleet_form:
                        sample.delete()
                        self.release_held()
                    got = 0  # the buffer holds the refused sample: nothing to answer
                    continue
                if got:
                    counts["states_skipped"] += 1
                if fleet_form:
                    self.release_held()
                    self.held_sample = sample
                got += 1
                seq = v.hdr0.seq
                if self.expected is not None and seq > self.expected:
                    counts["state_gaps"] += seq - self.expected
                self.expected = seq + 1
            if not got:
                if t_wake - last_state_ns > STATE_TIMEOUT_S * 1e9:
                    # No state for 20 ms: is the plant still there?
                    if not args.wait_for_plant:
                        # Absent before the first state is a plant not up yet (across hosts its
                        # node appears when the bridge mirrors it); dead, or absent after states
                        # came, is a plant gone.
                        peer = ports.peer("plant")
                        if peer == "dead" or (peer == "absent" and self.expected is not None):
                            return "the plant is gone"
                        if t_wake - last_state_ns > args.plant_timeout * 1e9:
                            raise RunError(f"no state from the plant for {args.plant_timeout:g} s; is plant-proc "
                                           f"running with --prefix {args.prefix}?")
                continue
            last_state_ns = t_wake
            h0 = v.hdr0
            k = h0.seq
            flags = h0.flags
            sim_time_ns = h0.sim_time_ns
            self.wake.record(t_wake - h0.publish_time_ns)
            if flags & c.FLAG_END_OF_RUN:
                return "end of run"
            lockstep = flags & c.FLAG_LOCKSTEP
            cpu_wake = 0 if lockstep else thread_ns()
            if first_seen is None:
                first_seen = k
            if die_at is not None and k >= die_at and first_seen < die_at:
                print(f"controller: --die-at-tick {die_at}: killing this process at tick {k} (testing)", file=sys.stderr, flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
            # The reference of this tick: in the ring, or among what arrived, or asked for.
            slot = k % RING
            if ring_seq[slot] != k:
                self.take_references()
                self.reference_request(k)
                if lockstep and ring_seq[slot] != k:
                    if not self.wait_for_references(lambda: ring_seq[slot] == k, PLANNER_TIMEOUT_S):
                        if Terminate.requested:
                            return "interrupted"
                        raise RunError(f"the planner stopped publishing (no reference for tick {k} within "
                                       f"{PLANNER_TIMEOUT_S:g} s)")
            held = not (ring_seq[slot] == k and ring_time[slot] == sim_time_ns)
            if held:
                # Hover, no extrapolation: at the last reference position, or in place.
                counts["held_references"] += 1
                ref_all.fill(0)
                if self.tracking:
                    np.add(last_pos, offsets, out=ref_pos)
                    ref_psi0.fill(last_psi[0, 0])
                else:
                    np.copyto(ref_pos, v.position)
                    np.copyto(ref_psi0, v.euler[:, 2])
            else:
                self.tracking = True
                src = ring_addr + slot * ref_size
                memmove(ref_addr, src, ref_size)
                memmove(last_ref_addr, src, ref_size)
                if n > 1:
                    np.copyto(ref_rest, ref_row0)
                if has_offsets:
                    np.add(ref_pos, offsets, out=ref_pos)
            # Vehicles whose state is not finite get a NaN command (refused by the plant for
            # that vehicle alone); the others are computed.
            np.isfinite(v.floats, out=finite)
            all_finite = bool(finite.all())
            if not all_finite:
                np.all(finite, axis=1, out=finite_rows)
                rows_all_valid = False
            elif not rows_all_valid:
                finite_rows.fill(True)
                rows_all_valid = True
            t_sim = sim_time_ns * 1e-9
            if fleet_form:
                # One call for the fleet, into the loaned sample itself.
                loan = publisher.loan_slice_uninit(n)
                address = loan.payload_ptr
                cv = command_cache.get(address)
                if cv is None:
                    cv = self._command_views_at(address)
                cv.saturation.fill(0)
                fs = v.fleet
                fs.seq = k
                fs.t = t_sim
                fs.all_valid = all_finite
                fleet_ref.held = held
                ret = compute_fleet(fs, fleet_ref, cv.out)
                if ret is not None:
                    if type(ret) is tuple and len(ret) == 2:
                        np.copyto(cv.u, ret[0])
                        np.copyto(cv.saturation, ret[1])
                    else:
                        np.copyto(cv.u, ret)
                if not all_finite:
                    np.logical_not(finite_rows, out=invalid_rows[:, 0])
                    np.copyto(cv.u, nan, where=invalid_rows)
                    cv.saturation[invalid_rows[:, 0]] = 0
                    counts["vehicle_states_rejected"] += n - int(np.count_nonzero(finite_rows))
                saturated = int(np.count_nonzero(cv.saturation))
                if saturated:
                    counts["saturated_commands"] += saturated
            else:
                cmd_u, cmd_sat = cv.u, cv.saturation
                for i in range(n):
                    s = states[i]
                    s.seq = k
                    s.t = t_sim
                    r = refs[i]
                    r.held = held
                    if all_finite or finite_rows[i]:
                        out = computes[i](s, r)
                        if type(out) is tuple and len(out) == 2:
                            u, sat = out
                            cmd_sat[i] = sat
                            if sat:
                                counts["saturated_commands"] += 1
                        else:
                            u = out
                            cmd_sat[i] = 0
                        cmd_u[i] = u
                    else:
                        counts["vehicle_states_rejected"] += 1
                        cmd_u[i] = nan
                        cmd_sat[i] = 0
            np.copyto(cv.ref_position, ref_pos)
            np.copyto(cv.ref_psi, ref_psi0)
            cv.seq.fill(counts["commands_computed"])
            cv.sim_time_ns.fill(sim_time_ns)
            cv.flags.fill(flags & c.FLAG_LOCKSTEP)
            cv.state_seq.fill(k)
            cv.received_ns.fill(t_wake)
            cpu = 0 if lockstep else thread_ns() - cpu_wake
            cv.cpu_ns.fill(cpu)
            t_pub = monotonic_ns()
            cv.publish_time_ns.fill(t_pub)
            if fleet_form:
                loan.assume_init().send()
                ports.loans += 1
                notifier.notify()
                # The state sample goes back to the plant as soon as the command is out.
                self.release_held()
            else:
                ports.send_bytes(publisher, notifier, cmd_addr, n, cmd_bytes)
            counts["commands_computed"] += 1
            counts["commands_sent"] += 1
            self.compute_h.record(t_pub - t_wake)
            if cpu:
                self.compute_cpu.record(cpu)
            # Off the critical path: keep the planner ahead, take what it sent.
            if k + self.lead // 2 > self.requested:
                frm = self.requested
                self.requested = k + self.lead
                self.request(frm, self.requested)
            self.take_references(REFS_PER_TICK)
            if held and self.tracking and not self.planner_gone_reported and t_pub - self.planner_checked_ns > 1e9:
                self.planner_checked_ns = t_pub
                if ports.peer("planner") != "alive":
                    self.planner_gone_reported = True
                    p = self.last_ref["position"][0]
                    print(f"controller: the planner is gone at tick {k}: holding the last reference position "
                          f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})", file=sys.stderr)
            if counts["commands_computed"] == WARMUP:
                self.steady = dict(loans=ports.loans, cycles=counts["commands_computed"],
                                   rss=_rss_bytes(), faults=resource.getrusage(resource.RUSAGE_SELF))

    def release_held(self):
        """Returns the state sample the fleet form holds, if any."""
        s = self.held_sample
        if s is not None:
            self.held_sample = None
            s.delete()

    def end_of_run(self):
        self.request(0, 0, c.FLAG_END_OF_RUN)

    def report(self, outcome, failure):
        ru = resource.getrusage(resource.RUSAGE_SELF)
        fields = dict(self.counts)
        steady = self.steady
        fields.update({
            "outcome": outcome,
            "failure": failure,
            "runtime": "python",
            "python": sys.version.split()[0],
            "iceoryx2": getattr(iox2, "__version__", None),
            "numpy": np.__version__,
            "controller_class": type(self.laws[0]).__name__,
            "form": "fleet" if self.fleet_form else "per-vehicle",
            "steady_allocations": None,
            "steady_loans": None if steady is None else self.ports.loans - steady["loans"],
            "steady_cycles": None if steady is None else self.counts["commands_computed"] - steady["cycles"],
            "steady_page_faults": None if steady is None else {
                "minor": ru.ru_minflt - steady["faults"].ru_minflt,
                "major": ru.ru_majflt - steady["faults"].ru_majflt},
            "memory_lock": {"off": "Off", "all": "All", "on-fault": "OnFault"}[self.args.mlock],
            "threads": 1,
            "input": "estimate" if self.scenario.flies_on_estimate else "truth",
            "rss_steady_start_bytes": None if steady is None else steady["rss"],
            "warnings": self.warnings,
            "histograms": {
                "controller_wake": self.wake.summary(),
                "controller_compute": self.compute_h.summary(),
                "controller_compute_cpu": self.compute_cpu.summary(),
            },
            "process": "controller",
            "rss_bytes": _rss_bytes(),
            "peak_rss_bytes": _status_bytes("VmHWM:"),
            "cpu_user_s": ru.ru_utime,
            "cpu_system_s": ru.ru_stime,
        })
        out = self.args.out
        os.makedirs(out, exist_ok=True)
        for h in (self.wake, self.compute_h, self.compute_cpu):
            with open(os.path.join(out, f"{h.name}.hgrm"), "w") as f:
                f.write(h.to_hgrm())
        with open(os.path.join(out, "controller.json"), "w") as f:
            f.write(json.dumps(fields, indent=2) + "\n")


def _status_bytes(field):
    """A field of /proc/self/status given in kB, in bytes (runtime::realtime::status_kib)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field):
                    return int(line.split()[1]) * 1024
    except OSError as e:
        print(f"controller: note: /proc/self/status: {e.strerror}", file=sys.stderr)
    return None


def _rss_bytes():
    return _status_bytes("VmRSS:")


def run(factory, argv=None, prog=None):
    """Runs a controller process: ``factory(vehicle, scenario)`` builds each vehicle's law (a
    :class:`Controller` subclass is such a factory), or, when the factory is a fleet one (a
    :class:`FleetController` subclass, or any callable with a true ``FLEET`` attribute),
    ``factory(vehicles, scenario)`` builds one law for the fleet. Exits with 0 at the end of the
    run, 1 on an error (one line naming it on stderr), 2 for a bad option (argparse)."""
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    args = parse_args(argv, prog)
    Terminate.install()
    rt = None
    try:
        rt = Runtime(factory, args)
        if not rt.start():
            return 0
        # The loop's allocations are Python's own ints and iceoryx2's sample objects, all freed
        # by reference counting: no cyclic collection pauses in flight.
        gc.collect()
        gc.freeze()
        gc.disable()
        outcome, failure = "failed", None
        try:
            outcome = rt.loop()
        except RunError as e:
            failure = str(e)
        except IOX2_ERRORS as e:
            failure = f"iceoryx2: {type(e).__name__}: {e}"
        finally:
            gc.enable()
        if outcome != "the plant is gone":
            rt.end_of_run()
        rt.report(outcome, failure)
        cnt = rt.counts
        print(f"controller: {outcome}: {cnt['commands_computed']} commands, {cnt['state_gaps']} state gaps, "
              f"{cnt['states_skipped']} skipped", file=sys.stderr)
        if failure is not None:
            raise RunError(failure)
        if outcome == "the plant is gone":
            raise RunError(f"the plant (plant-proc, prefix {args.prefix}) is gone: its node died or left; "
                           f"restart it, or run with --wait-for-plant")
        return 0
    except (RunError, ScenarioError) as e:
        print(f"controller: error: {e}", file=sys.stderr)
        return 1


def main(factory, argv=None, prog=None):
    """``sys.exit(run(...))``."""
    sys.exit(run(factory, argv, prog))
