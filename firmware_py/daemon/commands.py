"""The operator's commands to the control daemon (``rbfbot ctl``), applied in its loop.

The :class:`~firmware_py.daemon.command_socket.CommandServer` parses a request and, in its
own thread, :func:`prepare_request` reads what a ``follow`` by scenario name needs (file
reading stays off the loop); the loop then runs :meth:`CommandHandler.handle` in its slack:

* ``status``: the daemon's snapshot;
* ``rearm`` / ``disarm``: through the supervisor (zero torque and IDLE on a disarm);
* ``goto`` / ``stop`` / ``follow``: a new task (hold a position, hold where the robot is,
  follow a reference), only while RUNNING.

Every command and its answer is logged.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from firmware_py.core import config as cfgmod
from firmware_py.daemon.command_socket import (
    DisarmRequest,
    FollowRequest,
    GotoRequest,
    ReadyFollow,
    RearmRequest,
    Request,
    RequestError,
    StatusRequest,
    StopRequest,
)
from firmware_py.daemon.safety import SafetyState
from firmware_py.scenario.spec import load_scenario

if TYPE_CHECKING:
    from firmware_py.daemon.loop import ControlDaemon

__all__ = ["CommandHandler", "prepare_request"]

log = logging.getLogger("rbfbot.daemon")


class CommandHandler:
    """Applies the operator's requests to ``daemon`` (the command server's handler)."""

    def __init__(self, daemon: ControlDaemon) -> None:
        self._daemon = daemon

    def handle(self, req: Request) -> dict[str, Any]:
        """The reply to ``req`` (runs in the loop's slack); every command and its answer is
        logged."""
        d = self._daemon
        if isinstance(req, StatusRequest):
            return {"status": d.snapshot()}
        reply = self._apply(req)
        state = d.supervisor.state.value
        reply = {"state": state, "mode": d.task.mode, "target": d.task.target, **reply}
        log.info("command %s -> %s", req, {k: v for k, v in reply.items() if k != "status"})
        return reply

    def _apply(self, req: Request) -> dict[str, Any]:
        d = self._daemon
        sup = d.supervisor
        now = d.clock.now()
        if isinstance(req, RearmRequest):
            why = sup.request_rearm(now, d.drives.state)
            if why is not None:
                return {"ok": False, "error": f"cannot re-arm: {why}"}
            d.rearm(req.pose)
            if sup.state is not SafetyState.RUNNING:
                last = sup.last_fault
                return {"ok": False, "error": "re-arm failed: " + (
                    last.message if last is not None else sup.state.value)}
            return {"ok": True}
        if isinstance(req, DisarmRequest):
            if not sup.disarm(now):
                return {"ok": False, "error": f"nothing to disarm in state {sup.state.value}"}
            d.write_zero_and_idle()
            return {"ok": True}
        moving = isinstance(req, GotoRequest | FollowRequest | ReadyFollow)
        if moving and sup.state is not SafetyState.RUNNING:
            hint = ("rbfbot ctl rearm" if sup.state in (SafetyState.FAULT, SafetyState.SAFE_STOP)
                    else "wait for RUNNING")
            return {"ok": False, "error": f"cannot move in state {sup.state.value}: the drives "
                                          f"are not armed ({hint})"}
        task, t = d.task, d.t_ctrl
        if isinstance(req, GotoRequest):
            task.hold(req.x, req.y, f"goto ({req.x:g}, {req.y:g})", t, mode="goto")
        elif isinstance(req, StopRequest):
            task.hold(d.odo.x, d.odo.y, "stopped", t)
        elif isinstance(req, ReadyFollow):
            task.set_reference(req.reference, req.kinematic, "follow", req.name, t)
        elif isinstance(req, FollowRequest):
            if req.reference is None:  # a server without prepare_request: refuse, never
                return {"ok": False, "error": "follow by name is not prepared"}  # read here
            spec = req.reference
            law = "positioning_pd" if spec.kind == "setpoint" else d.res.controller.kinematic
            task.set_reference(spec, law, "follow", f"reference {spec.kind}", t)
        return {"ok": True}


def prepare_request(req: Request) -> Request:
    """In the command server's thread: a ``follow`` by scenario name becomes a
    :class:`ReadyFollow` (file reading stays off the loop). Only names from the config
    folders, or paths inside them, are followed; the reply never quotes the file.

    Raises:
        RequestError: the scenario is not allowed or not valid.
    """
    if not isinstance(req, FollowRequest) or not req.scenario:
        return req
    name = req.scenario
    try:
        path = cfgmod.resolve(name, "scenario")
        real = path.resolve()
        allowed = [d.resolve() for d in cfgmod.config_dirs()]
        if not any(real.is_relative_to(d) for d in allowed):
            raise RequestError(f"follow: {cfgmod.short(name)} is outside the config "
                               "folders; give a scenario name (rbfbot scenario --help)")
        other = load_scenario(str(path))
    except cfgmod.ConfigError as exc:
        log.warning("follow %r refused: %s", name[:200], exc)
        where = f" (key {exc.key})" if exc.key else ""
        raise RequestError(f"follow: scenario {cfgmod.short(name)} cannot be used"
                           f"{where}; the daemon's log says why") from None
    return ReadyFollow(other.scenario.reference, other.controller.kinematic,
                       other.scenario.name)
