"""Steps of an operator's journey in the console, shared by the browser tests."""

from __future__ import annotations

import time
import warnings

PROFILE = "Loading 3 kN at 5 Hz"
#: The largest force (N) the live force trace shows (its window runs on through idle and runs alike).
FORCE_PEAK = (
    "() => { const d = document.getElementById('plot-force').data; return d && d[1] ? Math.max(0, ...Array.from(d[1].y, Math.abs)) : 0; }"
)
FRAMES = "() => Number(document.getElementById('frame-count').textContent)"  # the frames shown beside the loop timing


def log_in(page, username: str, password: str) -> None:
    page.goto("/")
    page.get_by_label("Username", exact=True).fill(username)
    page.get_by_label("Password", exact=True).fill(password)
    page.get_by_role("button", name="Log in").click()
    page.locator("#hdr-user").filter(has_text=username).wait_for()


def bench_state(page) -> str:
    return page.locator("#hdr-state").get_attribute("data-state")


def wait_state(page, states: tuple[str, ...], timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = bench_state(page)
        if state in states:
            return state
        page.wait_for_timeout(200)
    trip = page.locator("#hdr-trip").inner_text()
    raise AssertionError(f"the header never showed {states} within {timeout_s:g} s (last: {bench_state(page)}; interlock: {trip})")


#: Trips that say the host starved the (``--no-realtime``) worker of CPU, not that the console failed.
HOST_STARVED = ("late_ticks",)


def start_run(page, attempts: int = 3) -> None:
    """Start run and wait until the header shows it running.

    On a loaded machine the unprivileged worker can miss its deadlines and trip on late
    ticks; then the operator clears the trip with Reset and starts again, as on the bench.
    """
    for attempt in range(1, attempts + 1):
        page.get_by_role("button", name="Start run").click()
        state = wait_state(page, ("running", "tripped"), 20)
        if state == "running":
            page.wait_for_timeout(1000)
            state = bench_state(page)
            if state == "running":
                return
        trip = page.locator("#hdr-trip").inner_text()
        if not any(cause in trip for cause in HOST_STARVED) or attempt == attempts:
            raise AssertionError(f"the run did not keep running (attempt {attempt}): {state}, interlock {trip}")
        warnings.warn(f"attempt {attempt}: the worker tripped on late ticks (host overloaded); Reset and retry", stacklevel=2)
        wait_state(page, ("tripped",), 30)
        deadline = time.monotonic() + 30
        while bench_state(page) != "idle" and time.monotonic() < deadline:
            page.get_by_role("button", name="Reset", exact=True).click()
            page.wait_for_timeout(500)
        wait_state(page, ("idle",), 10)


def settle_idle(page, timeout_s: float = 60) -> None:
    """Wait for an idle bench; a trip a starved host left behind (late ticks) is reset first.

    The operator takes control for the Reset (in the Bench view) and releases it again.
    """
    if wait_state(page, ("idle", "tripped"), timeout_s) == "idle":
        return
    trip = page.locator("#hdr-trip").inner_text()
    if not any(cause in trip for cause in HOST_STARVED):
        raise AssertionError(f"the bench is tripped, not by the host: {trip}")
    warnings.warn(f"the bench was left tripped ({trip}); Reset", stacklevel=2)
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Take control").click()
    deadline = time.monotonic() + 30
    while bench_state(page) != "idle" and time.monotonic() < deadline:
        page.get_by_role("button", name="Reset", exact=True).click()
        page.wait_for_timeout(500)
    wait_state(page, ("idle",), 10)
    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()
