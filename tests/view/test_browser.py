"""The view in a real headless Chromium: a mock flight drawn live, a formation change clicked on the page."""

from __future__ import annotations

import asyncio
import json
import os
import re
import sys
from pathlib import Path

import pytest

from tests.view.cdp import chromium, chromium_path

pytestmark = pytest.mark.slow

BROWSER = chromium_path()


async def _wait_for(page, expression: str, timeout_s: float = 30.0):
    async with asyncio.timeout(timeout_s):
        while True:
            value = await page.evaluate(expression)
            if value:
                return value
            await asyncio.sleep(0.2)


@pytest.mark.skipif(BROWSER is None, reason="no chromium on PATH (Debian: apt-get install chromium; .ci/run does)")
@pytest.mark.timeout(180)
async def test_page_draws_the_flight_and_clicks_a_formation_change(tmp_path: Path) -> None:
    summary_path = tmp_path / "summary.json"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "swarmctl", "shell", "--view", "--speed", "2", "--summary", str(summary_path),
        "--log", str(tmp_path / "log"),
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )
    assert proc.stdin is not None and proc.stdout is not None
    output: list[str] = []
    url_seen: asyncio.Future[str] = asyncio.get_running_loop().create_future()

    async def pump() -> None:
        assert proc.stdout is not None
        while line := (await proc.stdout.readline()).decode():
            output.append(line)
            found = re.search(r"view: (http://\S+)", line)
            if found and not url_seen.done():
                url_seen.set_result(found.group(1))

    pumping = asyncio.create_task(pump())
    try:
        async with asyncio.timeout(30):
            url = await url_seen
        assert re.search(r"\?token=[\w-]{16,}$", url)
        proc.stdin.write(b"takeoff\nformation row spacing 3\nmove 12 0 speed 1\n")
        await proc.stdin.drain()
        async with chromium(url, BROWSER) as page:  # type: ignore[arg-type]
            await _wait_for(page, "window.swarmView && window.swarmView.connected")
            await _wait_for(page, "window.swarmView.state && window.swarmView.state.moving", 60)
            first = await page.evaluate("window.swarmView.drawn")
            await asyncio.sleep(3.0)
            second = await page.evaluate("window.swarmView.drawn")
            attr = json.loads(await page.evaluate("document.getElementById('plan').dataset.drawn"))
            assert set(first) == {"uav1", "uav2", "uav3", "uav4"}
            for name in first:
                # the leader moves north at 1 m/s (2x speed): each vehicle drawn further north, higher on the page
                assert second[name]["n"] - first[name]["n"] > 1.0, (name, first[name], second[name])
            moved_up = [first[n]["y"] - second[n]["y"] for n in first]
            assert all(dy > 0 for dy in moved_up), moved_up  # north is up
            assert attr.keys() == second.keys()

            # a formation change, clicked with the mouse on the page's own controls
            await page.evaluate("document.getElementById('shape').value = 'column'")
            await page.evaluate("document.getElementById('spacing').value = '4'")
            await page.click_element("#btn-formation")
            reply = await _wait_for(page, "window.swarmView.replies.length && window.swarmView.replies[0]")
            assert reply == {"line": "formation column spacing 4 heading 0", "status": 200, "ok": True}, reply
            await _wait_for(page, "window.swarmView.state.formation && "
                                  "window.swarmView.state.formation.shape === 'column'")
            await _wait_for(page, "document.getElementById('st-formation').textContent.startsWith('column 4 m')")
            await asyncio.sleep(1.0)
            shot = tmp_path / "view.png"
            await page.screenshot(shot)
            assert shot.stat().st_size > 10_000
            if os.environ.get("SWARMCTL_VIEW_SCREENSHOT"):
                await page.screenshot(Path(os.environ["SWARMCTL_VIEW_SCREENSHOT"]))

            # land asks once (and sends nothing when the answer is no); abort is one click, no question
            await page.evaluate("window.asked = 0; window.confirm = () => { window.asked += 1; return false; }")
            await page.click_element("#btn-land")
            await asyncio.sleep(0.5)
            assert await page.evaluate("[window.asked, window.swarmView.replies.length]") == [1, 1]
            await _wait_for(page, "!window.swarmView.state.moving", 60)  # the script's move has ended
            await page.click_element("#btn-abort")
            reply = await _wait_for(page, "window.swarmView.replies.length > 1 && window.swarmView.replies[1]")
            assert reply == {"line": "abort", "status": 200, "ok": True}, reply
            assert await page.evaluate("window.asked") == 1
            await _wait_for(page, "window.swarmView.state.state === 'ground'", 60)
        proc.stdin.close()  # end of input: the session lands the swarm and exits 0
        async with asyncio.timeout(60):
            code = await proc.wait()
        await pumping
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        pumping.cancel()
    text = "".join(output)
    assert code == 0, text
    summary = json.loads(summary_path.read_text())
    names = [s["name"] for s in summary["steps"]]
    assert any("column formation, spacing 4 m" in n for n in names), names
    column = next(s for s in summary["steps"] if s["formation"] == "column")
    assert column["kind"] == "formation"
    # the page's command is logged like a typed one, in the flight log's events.csv
    events = (tmp_path / "log" / "events.csv").read_text()
    assert "command,,formation column spacing 4 heading 0 assign optimal" in events, events
    assert "command,,abort" in events and "abort,,abort: every vehicle lands now" in events, events
    assert "command,,land" not in events  # the land the operator declined was never sent
    assert summary["outcome"] == "completed" and summary["all_landed"]
