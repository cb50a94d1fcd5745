"""The bench's live view: pause and resume, the window, zoom that survives frames, the force
error and estimated-speed traces, the reconnect banner, and Abort at any scroll position."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.api.live import short_profile, unique, wait_run_final
from tests.browser.journey import FRAMES, log_in, settle_idle, start_run
from tests.browser.probe import PROBE, RENDERS

X_RANGE = "(id) => document.getElementById(id).layout.xaxis.range"
Y_RANGE = "(id) => document.getElementById(id).layout.yaxis.range"
T_END = "() => Number(document.getElementById('live-time').textContent)"  # run time of the latest sample drawn (x = 0)
FORCE_X = "(id) => Array.from(document.getElementById(id).data.at(-1).x)"  # the last trace of a plot


@pytest.fixture
def long_profile(admin) -> str:
    """A feasible 60 s sine (2 kN, 2 Hz) stored as a user profile: it outlasts the test."""
    body = short_profile(60.0, 2000.0, name=unique("live view 60 s"))
    response = admin.post("/profiles", json=body)
    assert response.status_code == 201, response.text
    return body["name"]


def span(page, plot_id: str) -> float:
    low, high = page.evaluate(X_RANGE, plot_id)
    return high - low


def wait_renders(page, count: int = 2) -> None:
    done = page.evaluate(RENDERS) + count
    page.wait_for_function(f"() => ({RENDERS})() >= {done}")


def test_live_view_controls_during_a_run(new_page, make_user, long_profile, admin, screenshots):
    username, password = make_user("operator")
    page = new_page()
    page.add_init_script(PROBE)
    dialogs = []
    page.on("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.dismiss()))
    log_in(page, username, password)
    settle_idle(page)
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=long_profile)
    start_run(page)
    run_id = page.locator("#hdr-run a").get_attribute("href").removeprefix("#/runs/")  # the header links to the run
    page.wait_for_function(f"() => ({T_END})() > 3", timeout=15_000)  # the run time at x = 0 is shown (to 0.1 s)

    # Every plot keeps its accessible name; the error and estimated-speed traces have data.
    for name in (
        "Force reference and force",
        "Force error",
        "Valve command and spool",
        "Test-article position and estimated speed",
        "Chamber pressures",
    ):
        assert page.get_by_role("img", name=name, exact=True).is_visible(), name
    error = page.evaluate("() => Array.from(document.getElementById('plot-error').data[0].y)")
    assert len(error) > 50
    assert 0 < max(abs(e) for e in error) < 2000, "the force error is reference minus force of a 2 kN sine"
    speed = page.evaluate(
        "() => { const d = document.getElementById('plot-position').data[1]; return { axis: d.yaxis, n: d.y.length, peak: Math.max(...Array.from(d.y, Math.abs)) }; }"
    )
    assert speed["axis"] == "y2" and speed["n"] > 50 and speed["peak"] > 0, speed
    assert page.evaluate("() => document.getElementById('plot-valve').layout.shapes.length") == 2  # the saturation band

    # The axes hold still while the traces move: x is the time before the latest sample, the
    # y range of a steady sine does not change from one redraw to the next.
    ranges = [(page.evaluate(X_RANGE, "plot-force"), page.evaluate(Y_RANGE, "plot-force"), page.evaluate(T_END))]
    for _ in range(3):
        wait_renders(page)
        ranges.append((page.evaluate(X_RANGE, "plot-force"), page.evaluate(Y_RANGE, "plot-force"), page.evaluate(T_END)))
    assert all(x == [-15, 0] for x, _, _ in ranges), ranges
    assert all(y == ranges[-1][1] for _, y, _ in ranges[1:]), f"the y range moved while the sine was steady: {ranges}"
    low, high = ranges[-1][1]
    assert low < -2000 and high > 2000 and high - low < 12_000, ranges[-1][1]
    assert ranges[-1][2] > ranges[0][2], "the latest sample did not advance"
    last_x = page.evaluate("() => { const x = document.getElementById('plot-force').data[1].x; return x[x.length - 1]; }")
    assert -0.5 < last_x <= 0.5, f"the latest force sample is drawn at {last_x} s, not at 0"

    # Window: the x span follows the choice.
    window = page.get_by_label("Window")
    assert span(page, "plot-force") == pytest.approx(15)
    for seconds in (5, 60, 15):
        window.select_option(label=f"{seconds} s")
        wait_renders(page)
        assert page.evaluate(X_RANGE, "plot-force") == [-seconds, 0]
        assert span(page, "plot-pressure") == pytest.approx(seconds)

    # Pause: frames are still taken in, the plots are not redrawn; Resume shows the latest.
    page.get_by_role("button", name="Pause", exact=True).click()
    page.get_by_role("button", name="Resume", exact=True).wait_for()
    page.wait_for_timeout(300)  # a redraw already under way finishes
    renders, frames, last = page.evaluate(RENDERS), page.evaluate(FRAMES), page.evaluate(T_END)
    page.wait_for_timeout(2000)
    assert page.evaluate(RENDERS) == renders, "the plots were redrawn while paused"
    assert page.evaluate(T_END) == last
    assert page.evaluate(FRAMES) > frames + 10, "frames stopped while paused"
    page.get_by_role("button", name="Resume", exact=True).click()
    page.get_by_role("button", name="Pause", exact=True).wait_for()
    wait_renders(page, 1)
    assert page.evaluate(T_END) > last + 1.5, "resume did not catch up with the frames taken in"

    # Zoom: a drag on the force plot zooms x; the zoom survives the frames; Follow returns.
    box = page.locator("#plot-force .nsewdrag").bounding_box()
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + 0.3 * box["width"], y)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.45 * box["width"], y + 2, steps=5)
    page.mouse.move(box["x"] + 0.5 * box["width"], y + 2, steps=5)
    page.mouse.up()
    page.get_by_role("button", name="Follow").wait_for(state="attached")
    page.wait_for_function("() => !document.getElementById('live-follow').disabled")
    zoomed, held = page.evaluate(X_RANGE, "plot-force"), page.evaluate(FORCE_X, "plot-force")
    following = page.evaluate(FORCE_X, "plot-error")
    assert zoomed[1] - zoomed[0] == pytest.approx(15 * 0.2, rel=0.15), zoomed
    assert -15 < zoomed[0] < zoomed[1] < 0, zoomed
    wait_renders(page, 3)
    assert page.evaluate(X_RANGE, "plot-force") == pytest.approx(zoomed), "a frame reset the user's zoom"
    assert page.evaluate(FORCE_X, "plot-force") == held, "the zoomed plot's data moved under the zoom"
    assert page.evaluate(FORCE_X, "plot-error") != following, "the other plots keep following"
    assert page.evaluate(X_RANGE, "plot-error") == [-15, 0]
    page.get_by_role("button", name="Follow").click()
    wait_renders(page)
    assert page.evaluate(X_RANGE, "plot-force") == [-15, 0]
    assert page.evaluate(FORCE_X, "plot-force") != held
    page.screenshot(path=str(screenshots / "bench-live.png"))

    # Abort: reachable with the page scrolled to the bottom, and it asks nothing.
    page.evaluate("() => window.scrollTo(0, document.body.scrollHeight)")
    assert page.evaluate("() => window.scrollY") > 0
    abort = page.locator("#hdr-abort")
    box = abort.bounding_box()
    assert box["y"] >= 0 and box["y"] + box["height"] <= 1000, f"Abort is off screen when scrolled: {box}"
    for fx, fy in ((0.5, 0.5), (0.05, 0.1), (0.95, 0.1), (0.05, 0.9), (0.95, 0.9)):
        top = page.evaluate("([x, y]) => document.elementFromPoint(x, y).id", [box["x"] + fx * box["width"], box["y"] + fy * box["height"]])
        assert top == "hdr-abort", f"something covers Abort at {fx}, {fy}: #{top}"
    page.get_by_role("button", name="Abort", exact=True).first.click()
    settle_idle(page)  # a trip a starved host left behind is reset first
    assert wait_run_final(admin, run_id)["state"] == "aborted"
    assert dialogs == [], f"Abort asked for confirmation: {dialogs}"
    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()


def test_reconnect_banner_while_the_stream_is_down(new_page, make_user):
    username, password = make_user("viewer")
    page = new_page()
    sockets, blocked = [], []

    def route(ws):
        if blocked:
            ws.close(code=1011, reason="blocked by the test")
        else:
            ws.connect_to_server()
            sockets.append(ws)

    page.route_web_socket("**/api/v1/stream", route)
    log_in(page, username, password)
    page.wait_for_function(f"() => ({FRAMES})() > 5")
    banner = page.locator("#stream-banner")
    expect(banner).to_be_hidden()

    # The server side drops the socket and refuses the reconnections for a while.
    blocked.append(True)
    sockets[-1].close(code=1011, reason="dropped by the test")
    alert = page.get_by_role("alert").filter(has_text="reconnecting")
    alert.wait_for(timeout=5_000)
    frames = page.evaluate(FRAMES)
    page.wait_for_timeout(2500)
    assert banner.is_visible(), "the banner went away while the stream was still down"
    assert page.evaluate(FRAMES) == frames
    attempts = len(sockets)

    # The stream comes back: frames flow and the banner goes.
    blocked.clear()
    banner.wait_for(state="hidden", timeout=15_000)
    assert len(sockets) > attempts
    assert page.evaluate(FRAMES) > frames
