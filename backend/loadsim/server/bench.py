"""The bench as the services see it: the worker's commands, the lease and its rule, the controller in force."""

from __future__ import annotations

from sqlalchemy.orm import Session

from loadsim.controller import compensator
from loadsim.profiles import Profile
from loadsim.runtime.channel import ChannelError
from loadsim.runtime.runspec import controller_settings
from loadsim.runtime.status import WorkerStatus
from loadsim.server import audit
from loadsim.server.errors import Conflict, Invalid
from loadsim.storage.models import Run, User

__all__ = [
    "abort",
    "change_controller",
    "command",
    "release_lease",
    "require_lease",
    "take_lease",
    "worker_call",
    "worker_status",
]


def require_lease(state, user) -> None:
    """Conflict unless ``user`` holds the bench's lease."""
    if not state.lease.held_by(user.id):
        holder = state.lease.describe()
        who = f"held by {holder['username']}" if holder else "not taken"
        raise Conflict(f"take the bench's lease first (it is {who})")


def worker_call(state, command: str, **args) -> dict:
    """A command to the worker; its refusal (or its absence) is a Conflict. A fault inside the
    worker (WorkerInternalError) is not a refusal and goes on to the caller."""
    try:
        return state.worker.request(command, **args)
    except ChannelError as exc:
        raise Conflict(str(exc)) from None


def worker_status(state) -> WorkerStatus:
    """The worker's status now, asked of it (not the last heartbeat's); Conflict if it does not answer."""
    try:
        return state.worker.request_status()
    except ChannelError as exc:
        raise Conflict(str(exc)) from None


def take_lease(state, session: Session, user: User, remote_addr: str) -> dict:
    """Take or renew the bench's exclusive control; the lease as it now is. A renewal keeps the
    purpose (an execution's lease stays the execution's) and is not audited."""
    holder = state.lease.holder()
    renewing = holder is not None and holder.user_id == user.id
    if state.lease.take(user.id, user.username, holder.purpose if renewing else "operator") is None:
        using = state.lease.in_use()
        during = f" ({using} is in progress under its lease)" if using else ""
        raise Conflict(f"the bench is controlled by {state.lease.describe()['username']}{during}")
    if not renewing:
        audit.log(session, user, "lease_taken", "", remote_addr)
    return state.lease.describe()


def renew_lease(state, user: User) -> dict:
    """Renew the lease this user holds; never takes one (a renewal crossing a release, or sent
    after it from a page that has not seen it yet, must not take the bench back)."""
    holder = state.lease.holder()
    if holder is None or holder.user_id != user.id or state.lease.take(user.id, user.username, holder.purpose) is None:
        raise Conflict("you do not hold the lease")
    return state.lease.describe()


def release_lease(state, session: Session, user: User, remote_addr: str) -> None:
    """Give up the lease (an armed bench is disarmed); refused during a run and to anyone not holding it."""
    state.executor.refuse_manual_control()
    using = state.lease.in_use()
    if using and state.lease.held_by(user.id):
        raise Conflict(f"{using} is in progress: the lease stays with it until it ends")
    if not state.lease.release(user.id):
        raise Conflict("you do not hold the lease")
    audit.log(session, user, "lease_released", "", remote_addr)


def command(state, session: Session, user: User, name: str, remote_addr: str, lease_holder: bool = True) -> dict:
    """An audited command to the worker (arm, disarm, reset); with ``lease_holder``, only the
    lease's holder may give it and never while an execution controls the bench."""
    if lease_holder:
        state.executor.refuse_manual_control()
        require_lease(state, user)
    result = worker_call(state, name)
    audit.log(session, user, name, "", remote_addr)
    return result


def abort(state, session: Session, user: User, remote_addr: str, name: str = "abort") -> dict:
    """Controlled unload of whatever runs or is armed (any operator); a plan's execution is aborted
    too. ``name`` ``valve_off``: the valve closes at once instead, ending any unload there."""
    execution_id = state.executor.active_id()
    if execution_id is not None:
        state.executor.abort(execution_id, f"aborted by {user.username}", wait_s=0.0)  # its thread ends the execution
    try:
        result = state.worker.request(name)
    except ChannelError as exc:
        if execution_id is None:
            raise Conflict(str(exc)) from None
        result = {"state": state.worker.status.state}  # between steps: nothing was moving
    audit.log(session, user, f"bench_{name}", "" if execution_id is None else f"execution {execution_id}", remote_addr)
    return result


def change_controller(state, session: Session, user: User, overrides: dict, remote_addr: str) -> dict:
    """Switch feedforward paths and change gains bumplessly (lease holder); recorded in a running
    run's settings history. During a run the change applies to the run's settings in force (what
    it does not name stays as it is), and no online compensator joins a run playing a drive. The
    worker's answer: the controller in force, the run and its time."""
    state.executor.refuse_manual_control()
    require_lease(state, user)
    status = worker_status(state)
    running = session.get(Run, status.run.run_id) if status.run is not None else None
    # ConfigError naming the field before the worker sees it
    settings = controller_settings(state.bench, overrides, status.controller if status.run is not None else None)
    if running is not None:
        compensator.refuse_inapplicable(Profile.model_validate(running.profile_snapshot), settings)
    if running is not None and (running.compensator or {}).get("method") == "drive":
        switched = compensator.method(settings)
        if switched != "none":
            section = {"apc": "amplitude_phase_control", "pvc": "peak_valley_control"}[switched]
            raise Invalid(
                ["body", "controller", section, "enabled"], f"run {running.id} plays a stored drive: no online compensator runs beside it"
            )
    result = worker_call(state, "set_controller", controller=overrides)
    run = session.get(Run, result["run_id"]) if result.get("run_id") else None
    if run is not None:
        change = {"time_s": round(result["time_s"], 3), "user": user.username, "change": overrides}
        run.settings_history = [*run.settings_history, change]
    audit.record(session, user, "controller_changed", run.id if run else "", remote_addr, details_controller=overrides)
    session.commit()
    return result
