"""Regenerate the README's pictures (docs/*.png): a frame of each animation kind, a
screenshot of an HTML report and one of the live page (these two need Debian's chromium and
chromium-driver, and selenium). Run from the repository: .venv/bin/python docs/frames.py"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from workbench.animate import Scene, load_motion  # noqa: E402
from workbench.solve import solve  # noqa: E402

FRAMES = {  # shipped problem: (time [s] of the frame, picture)
    "ct-joint": (14.0, "animate-control.png"),
    "impedance-plane": (3.0, "animate-impedance.png"),
    "potentials-slalom-1": (2.0, "animate-potentials.png"),
    "manipulability": (6.2, "animate-manipulability.png"),
}


def main() -> None:
    from tests.helpers import PROBLEMS

    with tempfile.TemporaryDirectory() as tmp:
        for name, (t, picture) in FRAMES.items():
            out = Path(tmp) / name
            solve(PROBLEMS / f"{name}.toml", out, progress=lambda m: None, plots=name == "impedance-plane")
            scene = Scene(load_motion(out), dpi=80)
            scene.draw(t)
            scene.fig.savefig(HERE / picture)
            print(f"wrote {HERE / picture}")
        from tests.test_app import PROBLEM, _browser
        from workbench.app import App, ImpedanceSim
        from workbench.report import write

        browser = _browser()
        try:
            write(Path(tmp) / "impedance-plane")
            browser.set_window_size(1100, 900)
            browser.get((Path(tmp) / "impedance-plane" / "index.html").as_uri())
            time.sleep(1)
            browser.save_screenshot(str(HERE / "report.png"))
            print(f"wrote {HERE / 'report.png'}")
            app = App(ImpedanceSim(PROBLEM))
            browser.set_window_size(1280, 960)
            browser.get(app.start(port=8185, say=print))
            time.sleep(5)
            app.sim.set_gain("K_P", 5000.0)  # the plot shows the step to the new resting force
            app.sliders["K_P"].value = 5000.0
            time.sleep(1.0)
            browser.save_screenshot(str(HERE / "app.png"))
            app.stop()
            print(f"wrote {HERE / 'app.png'}")
        finally:
            browser.quit()


if __name__ == "__main__":
    main()
