#!/usr/bin/env python3
"""A complete polyarm IK process in Python: a damped pseudo-inverse with numpy.

It takes the `ik` role of a running stack (docs/protocol.md): it waits on the
planner's setpoints, turns each tip target into q_ref, q̇_ref and q̈_ref for
the same task cycle, and publishes them for safety. Start it beside a stack
that runs without an IK (`polyarm run --ik external`), or in place of one
that you stop (a live swap):

    target/python-ik-venv/bin/python examples/python-ik/ik.py --namespace main

The solve, per setpoint, from the last reference q (or the measured joints
after a reset): two damped Newton steps on the tip position,
q ← q + Jᵀ(JJᵀ + λ²I)⁻¹(x_ref − x(q)); then q̇_ref = J⁺ẋ_ref at the new q,
and q̈_ref the change of q̇_ref over the task time since the last one.
"""

import argparse
import ctypes
import json
import sys
import time

import iceoryx2 as iox2
import numpy as np

from messages import (
    BUFFER,
    FLAG_DONE,
    FLAG_REPEAT,
    MAX_NODES,
    OBSERVERS,
    PHASE_DONE,
    STATE_FLAG_FLOOR,
    ReferenceHeader,
    SetpointMsg,
    StateHeader,
)

# ReferenceHeader.solver of this IK (100 and up are third-party IKs).
SOLVER_CODE = 101


def now_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class DampedPinv:
    """The IK itself, apart from transport: n equal links of length l."""

    def __init__(self, links, link_length, damping):
        self.n, self.l, self.damping = links, link_length, damping
        self.q = np.zeros(links)
        self.qd = np.zeros(links)

    def reset(self, measured):
        self.q = np.array(measured, dtype=float)
        self.qd = np.zeros(self.n)

    def _tip_and_jacobian(self, q):
        phi = np.cumsum(q)
        c, s = self.l * np.cos(phi), self.l * np.sin(phi)
        # Joint i moves every link from i on: J[:, i] = Σ_{j ≥ i} (−s_j, c_j).
        jac = np.vstack((-np.cumsum(s[::-1])[::-1], np.cumsum(c[::-1])[::-1]))
        return np.array([c.sum(), s.sum()]), jac

    def _pinv_times(self, jac, v):
        jjt = jac @ jac.T + self.damping * np.eye(2)
        return jac.T @ np.linalg.solve(jjt, v)

    def solve(self, target, velocity, elapsed):
        q = self.q
        for _ in range(2):
            tip, jac = self._tip_and_jacobian(q)
            q = q + self._pinv_times(jac, target - tip)
        _, jac = self._tip_and_jacobian(q)
        qd = self._pinv_times(jac, velocity)
        qdd = (qd - self.qd) / elapsed
        self.q, self.qd = q, qd
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))):
            raise ValueError("non-finite reference")
        return q, qd, qdd


def open_pubsub(node, name, payload, header, subscribers):
    """A publish-subscribe service with the stack's QoS (docs/protocol.md)."""
    builder = node.service_builder(iox2.ServiceName.new(name)).publish_subscribe(payload)
    if header is not None:
        builder = builder.user_header(header)
    return (
        builder.max_publishers(1)
        .max_subscribers(subscribers)
        .max_nodes(MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(BUFFER)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(True)
        .open_or_create()
    )


def open_event(node, name, listeners):
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(1)
        .max_listeners(listeners)
        .max_nodes(MAX_NODES)
        .open_or_create()
    )


def as_array(sample, expected):
    """The sample's f64 slice as a numpy copy (the sample is released after).

    iceoryx2 0.10.0's Python binding gives the slice length of a sample from
    a Rust publisher in bytes: `expected` values are read when the sample
    holds exactly that many, counted either way; None otherwise.
    """
    sl = sample.payload()
    if sl.number_of_elements not in (expected, expected * ctypes.sizeof(ctypes.c_double)):
        return None
    ptr = ctypes.cast(sl.data_ptr, ctypes.POINTER(ctypes.c_double))
    return np.ctypeslib.as_array(ptr, shape=(expected,)).copy()


class Ik:
    """The IK process: the protocol's rules around `DampedPinv`."""

    def __init__(self, args):
        self.args = args
        ns = args.namespace
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(f"iox2_{ns}_")
        self.node = (
            iox2.NodeBuilder.new()
            .config(config)
            .name(iox2.NodeName.new("ik"))
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
        base = f"polyarm/{ns}"
        self.setpoints = (
            open_pubsub(self.node, f"{base}/planner/setpoint", SetpointMsg, None, 1 + OBSERVERS)
            .subscriber_builder()
            .buffer_size(BUFFER)
            .create()
        )
        self.setpoint_events = open_event(self.node, f"{base}/planner/setpoint", 1 + OBSERVERS).listener_builder().create()
        self.states = (
            open_pubsub(self.node, f"{base}/arm/state", iox2.Slice[ctypes.c_double], StateHeader, 3 + OBSERVERS)
            .subscriber_builder()
            .buffer_size(BUFFER)
            .create()
        )
        self.reference_service = open_pubsub(
            self.node, f"{base}/ik/reference", iox2.Slice[ctypes.c_double], ReferenceHeader, 1 + OBSERVERS
        )
        self.reference_events = open_event(self.node, f"{base}/ik/reference", 1 + OBSERVERS).notifier_builder().create()
        self.publisher = None
        self.solver = None
        self.n = 0
        self.measured = None
        self.config_hash = None
        self.last_run_cycle = None
        self.gap_cycles = args.gap_cycles
        self.sent = {}
        self.counts = {"cycles": 0, "resent": 0, "resets": 0, "failed": 0, "bad": 0}
        # Time from taking a setpoint to sending its reference, ns.
        self.compute_ns = []

    def take_states(self):
        while True:
            sample = self.states.receive()
            if sample is None:
                return
            h = sample.user_header().contents
            phase, links, flags = h.phase, h.links, h.flags
            values = as_array(sample, 2 * links)
            sample.delete()
            if flags & STATE_FLAG_FLOOR:
                sys.exit("ik.py: refuses to run beside the bench's floor arm_sim")
            if links == 0 or values is None or not np.all(np.isfinite(values)):
                self.counts["bad"] += 1
                continue
            if self.solver is None:
                self.n = links
                self.solver = DampedPinv(links, self.args.link_length, self.args.damping)
                self.publisher = (
                    self.reference_service.publisher_builder()
                    .initial_max_slice_len(3 * links)
                    .max_loaned_samples(1)
                    .create()
                )
                print(f"ik.py: {links} links, namespace '{self.args.namespace}'", file=sys.stderr)
            if links == self.n:
                self.measured = values[: self.n]
            if phase == PHASE_DONE:
                raise SystemExit(0)

    def take_setpoints(self):
        pending = []
        while True:
            sample = self.setpoints.receive()
            if sample is None:
                break
            m = SetpointMsg.from_buffer_copy(sample.payload().contents)
            sample.delete()
            values = list(m.position) + list(m.velocity) + list(m.acceleration)
            if not all(np.isfinite(values)):
                self.counts["bad"] += 1
                continue
            if self.config_hash is None:
                self.config_hash = m.config_hash
            elif m.config_hash != self.config_hash:
                sys.exit(f"ik.py: config mismatch: setpoints with stack hash {m.config_hash:016x} after {self.config_hash:016x}")
            pending.append(m)
        pending.sort(key=lambda m: m.run_cycle)
        return pending

    def send(self, m, q, qd, qdd, compute_ns, repeat=False):
        n = self.n
        sample = self.publisher.loan_slice_uninit(3 * n)
        ptr = ctypes.cast(sample.payload().data_ptr, ctypes.POINTER(ctypes.c_double))
        out = np.ctypeslib.as_array(ptr, shape=(3 * n,))
        out[:n], out[n : 2 * n], out[2 * n :] = q, qd, qdd
        h = sample.user_header().contents
        h.cycle, h.since_cycle, h.run_cycle = m.cycle, m.since_cycle, m.run_cycle
        h.config_hash = m.config_hash
        h.stamps = m.stamps
        h.stamps.ik_ns = now_ns()
        flags = m.flags & (FLAG_DONE | FLAG_REPEAT) | (FLAG_REPEAT if repeat else 0)
        h.links, h.flags, h.solver, h._reserved = n, flags, SOLVER_CODE, 0
        h.compute_ns = compute_ns
        sample.assume_init().send()
        self.reference_events.notify()

    def answer(self, m):
        started = now_ns()
        solved_before = self.last_run_cycle is not None and m.run_cycle <= self.last_run_cycle
        repeat = solved_before and m.run_cycle in self.sent
        if repeat:
            q, qd, qdd = self.sent[m.run_cycle]
            self.counts["resent"] += 1
        else:
            if solved_before:
                self.last_run_cycle = None
            dt = self.args.period
            if self.last_run_cycle is None or m.run_cycle > self.last_run_cycle + self.gap_cycles:
                self.solver.reset(self.measured)
                self.counts["resets"] += 1
                periods = 1
            else:
                periods = max(1, m.run_cycle - self.last_run_cycle)
            try:
                q, qd, qdd = self.solver.solve(
                    np.array(m.position), np.array(m.velocity), dt * periods
                )
            except (ValueError, np.linalg.LinAlgError) as e:
                self.counts["failed"] += 1
                print(f"ik.py: cannot solve task cycle {m.run_cycle}: {e}", file=sys.stderr)
                return
            self.last_run_cycle = m.run_cycle
            self.sent[m.run_cycle] = (q, qd, qdd)
            self.sent.pop(m.run_cycle - BUFFER, None)
            self.counts["cycles"] += 1
        # A reference sent again was not solved: no compute time (safety's
        # lead-miss causes take its send as its start).
        compute_ns = 0 if repeat else now_ns() - started
        if not repeat:
            self.compute_ns.append(compute_ns)
        self.send(m, q, qd, qdd, compute_ns, repeat)
        if m.flags & FLAG_DONE:
            raise SystemExit(0)

    def run(self):
        deadline = time.monotonic() + self.args.timeout
        while True:
            # Blocks until the planner notifies a setpoint (or 100 ms pass);
            # SIGINT or SIGTERM ends the wait, and the IK exits cleanly.
            try:
                self.setpoint_events.timed_wait(iox2.Duration.from_millis(100))
                self.node.wait(iox2.Duration.from_secs(0))
            except (iox2.ListenerWaitError, iox2.NodeWaitFailure):
                return
            self.take_states()
            pending = self.take_setpoints()
            if not pending:
                if self.solver is None and time.monotonic() > deadline:
                    sys.exit(f"ik.py: no state came within {self.args.timeout} s in namespace '{self.args.namespace}': is the stack running?")
                continue
            if self.measured is None:
                continue
            for m in pending:
                self.answer(m)


def main():
    p = argparse.ArgumentParser(description="polyarm IK in Python (damped pseudo-inverse)")
    p.add_argument("--namespace", default="main", help="the stack's namespace (default main)")
    p.add_argument("--link-length", type=float, default=1.0, help="link length l, m (default 1)")
    p.add_argument("--rate", type=float, default=1000.0, help="the stack's rate_hz (default 1000)")
    p.add_argument("--damping", type=float, default=1e-8, help="λ², m² (default 1e-8)")
    p.add_argument("--gap-cycles", type=int, default=3, help="the stack's deadline_cycles (default 3)")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the first state")
    p.add_argument("--report", help="write the end-of-run counts here (JSON), like the other processes")
    args = p.parse_args()
    args.period = 1.0 / args.rate
    ik = Ik(args)
    try:
        ik.run()
    finally:
        report = {"solver": "python-damped-pinv", **ik.counts}
        if ik.compute_ns:
            p50, p99 = np.percentile(ik.compute_ns, [50, 99])
            report["compute_ns"] = {"p50": int(p50), "p99": int(p99), "count": len(ik.compute_ns)}
        print(f"ik.py: {report}", file=sys.stderr)
        if args.report:
            with open(args.report, "w") as f:
                json.dump(report, f)


if __name__ == "__main__":
    main()
