"""The checks of `rtctl check` that drive the amplifier: enable (the drive's state machine
walked), a small move that shows the direction, disable, the drive's watchdog on the controller
provoked, and the fault it raises cleared. Protocol-free: what differs between protocols the
hardware says (`hw.supervision`, `hw.state_name`)."""

from __future__ import annotations

import math

import numpy as np

from rtctl.app.checklist import FAIL, PASS, SKIP, Session, Verdict, timed
from rtctl.core.hal import DriveState, Status

DISABLED, ENABLED, FAULT = DriveState.DISABLED, DriveState.ENABLED, DriveState.FAULT


def enable(session: Session) -> Verdict:
    hw, s, m = session.hw, session.stepper, session.m
    enable_s = session.config.safety.enable_timeout_s
    if m.drive_state == FAULT:
        hw.request_fault_reset()
        hw.activate()
        s.until(lambda: m.drive_state != FAULT, enable_s, 0.0)
    hw.activate()
    walked = [hw.state_name]

    def enabled() -> bool:
        if hw.state_name != walked[-1]:
            walked.append(hw.state_name)
        return m.drive_state == ENABLED

    took = s.until(enabled, enable_s, 0.0)
    return timed(
        took,
        f"enabled {{ms}} after the request ({' → '.join(walked)})",
        f"not enabled within {enable_s:g} s (state {hw.state_name}, fault "
        f"{hw.describe_fault(m.fault_code)}; walked {' → '.join(walked)})",
        "the amplifier's enable input and interlocks (e-stop), and safety.enable_timeout_s",
    )


def disable(session: Session) -> Verdict:
    s, m = session.stepper, session.m
    enable_s = session.config.safety.enable_timeout_s
    session.hw.deactivate()
    took = s.until(lambda: m.drive_state == DISABLED, enable_s, None)
    return timed(
        took,
        "disabled {ms} after the request",
        f"still {session.hw.state_name} {enable_s:g} s after the request",
        "the amplifier's enable handling: it must drop its output on a command with Enable cleared",
    )


def direction(session: Session) -> Verdict:
    config, s, m = session.config, session.stepper, session.m
    cfg = config.check
    start_counts, start_t = m.counts, s.t
    reported: list[float] = []
    stopped = ""
    for _ in range(max(1, round(cfg.duration_s * config.rate_hz))):
        status, reason = s.step(cfg.command, supervise=True)
        if reason is not None:
            stopped = f"safety stop: {reason}"
            break
        if status == Status.OK:
            reported.append(m.velocity)
        travel = (m.counts - start_counts) * 2.0 * math.pi / config.encoder.counts_per_rev
        if abs(m.velocity) > cfg.max_velocity:
            stopped = f"stopped at |velocity| {abs(m.velocity):.3g} > {cfg.max_velocity:g} rad/s"
            break
        if abs(travel) > cfg.max_travel:
            stopped = f"stopped at |travel| {abs(travel):.3g} > {cfg.max_travel:g} rad"
            break
    moved = m.counts - start_counts
    elapsed = s.t - start_t
    for _ in range(round(0.05 * config.rate_hz)):  # let the command back to zero
        s.step(0.0)
    rad = moved * 2.0 * math.pi / config.encoder.counts_per_rev
    differenced = rad / elapsed if elapsed > 0 else math.nan
    mean_reported = float(np.mean(reported)) if reported else math.nan
    # the drive's velocity against the position: within 25 % or two counts over the run
    tolerance = 0.25 * abs(differenced) + 2 * 2.0 * math.pi / config.encoder.counts_per_rev / max(
        elapsed, config.period_s
    )
    agrees = abs(mean_reported - differenced) <= tolerance
    figure = (
        f"{cfg.command:+g} for {elapsed:.2f} s: {moved:+d} counts ({rad:+.4g} rad); velocity "
        f"{mean_reported:+.3g} rad/s reported, {differenced:+.3g} differenced"
    )
    if stopped and not stopped.startswith("stopped at"):
        return Verdict(FAIL, f"{figure}; {stopped}", "the safety limits")
    if stopped:
        figure += f" ({stopped})"
    if moved < cfg.min_counts:
        if moved <= -cfg.min_counts:
            hint = (
                "the encoder counts down for a positive command: the motor leads or the "
                "encoder's A/B channels are swapped (fix one, not both)"
            )
        else:
            hint = (
                f"it moved less than check.min_counts ({cfg.min_counts}): friction beyond "
                "check.command, a brake, the amplifier's output stage, the encoder's wiring"
            )
        return Verdict(FAIL, figure, hint)
    if not agrees:
        return Verdict(
            FAIL,
            figure,
            "the drive's velocity scaling and sign against its counts per revolution "
            "(encoder.counts_per_rev)",
        )
    return Verdict(PASS, figure)


def watchdog(session: Session) -> Verdict:
    """Commands stop while SYNC goes on (the drive keeps answering and reporting its state):
    the drive's own watchdog on the controller must fault it in time. Tells the fault clear
    whether there is a fault to clear (`seen["no fault"]`: why not)."""
    config, hw, s, m = session.config, session.hw, session.stepper, session.m
    sup = hw.supervision
    hw.activate()
    if s.until(lambda: m.drive_state == ENABLED, config.safety.enable_timeout_s, 0.0) is None:
        session.seen["no fault"] = "the amplifier did not enable again"
        return Verdict(SKIP, "the amplifier did not enable again")
    s.step(0.0)
    trigger = sup.watchdog_trigger if sup else "commands stopped"
    setting = sup.watchdog_setting if sup else "the drive's command watchdog setting"
    if sup is not None and sup.watchdog_s is not None:
        timeout, named = sup.watchdog_s, "set to"
    else:
        timeout, named = config.check.watchdog_timeout_s, "check.watchdog_timeout_s"
    allowed = timeout + 2 * config.period_s
    waited = 2.0 * timeout + 0.1
    took = s.until(lambda: m.drive_state == FAULT, waited, None)
    if took is None:
        session.seen["no fault"] = "the watchdog raised no fault to clear"
        return Verdict(
            FAIL,
            f"{trigger}: still {hw.state_name} {waited:.3g} s later (expected a fault within "
            f"{timeout * 1e3:g} ms)",
            f"{setting}; without it a stalled controller leaves the last command applied",
        )
    ok = hw.is_watchdog_fault(m.fault_code) and took <= allowed
    return Verdict(
        PASS if ok else FAIL,
        f"{trigger}: faulted ({hw.describe_fault(m.fault_code)}) after "
        f"{took * 1e3:.0f} ms ({named} {timeout * 1e3:g} ms)",
        "" if ok else f"{setting}, against {named}",
    )


def fault_clear(session: Session) -> Verdict:
    if "no fault" in session.seen:
        return Verdict(SKIP, str(session.seen["no fault"]))
    s, m = session.stepper, session.m
    enable_s = session.config.safety.enable_timeout_s
    session.hw.request_fault_reset()
    cleared = s.until(lambda: m.drive_state != FAULT, enable_s, 0.0)
    return timed(
        cleared,
        "cleared {ms} after FaultReset",
        f"still faulted {enable_s:g} s after FaultReset",
        "the drive's fault reset (FaultReset with Enable cleared) and what else holds the fault",
    )
