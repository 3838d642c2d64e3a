"""Drive MeshLab 2020.09's GUI for the screenshots in docs/ (run by screenshots.sh).

Run with Debian's ``/usr/bin/python3`` (it needs ``pyatspi``, the accessibility
client, which is not on PyPI), inside ``dbus-run-session``::

    dbus-run-session -- /usr/bin/python3 screenshots_gui.py FRAME.ply OUT_DIR MENUS.json

``MENUS.json`` maps each Filters submenu title to the MeshLab names of our
filters that must be in it (screenshots.sh writes it from the registry).

Every menu entry, dialog and button is found by its name through the
accessibility tree (AT-SPI) that Qt publishes, and clicked at the position the
tree gives; each step waits for its result and stops with a message when it is
not there (a wrong dialog, a MeshLab warning, a filter that did not run), so a
picture is only written when it shows what its name says.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gi.repository import GLib

SCREEN = (1280, 860)
MENU = "Quality Measure and Computations"
SEGMENT = "Segmentation: Hierarchical Skeleton-based (thesis 4.2)"


class StepFailed(RuntimeError):
    """A step of the GUI session did not give the expected result."""


def _pump() -> None:
    """Dispatch the accessibility events received so far (new windows, changed names) to pyatspi's cache."""
    context = GLib.MainContext.default()
    while context.pending():
        context.iteration(False)


def wait_for(what: str, probe, timeout: float = 30.0, interval: float = 0.25):
    """Poll ``probe()`` until it returns something truthy; :class:`StepFailed` naming ``what`` otherwise."""
    end = time.monotonic() + timeout
    while True:
        _pump()
        try:
            value = probe()
        except GLib.Error:  # an object of the tree went away while windows open and close
            value = None
        if value:
            return value
        if time.monotonic() > end:
            raise StepFailed(f"{what}: not seen within {timeout:.0f} s")
        time.sleep(interval)


def start_xvfb() -> tuple[subprocess.Popen, str]:
    """Xvfb on a free display (it writes the number it took to a pipe)."""
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24",
                             "-nolisten", "tcp"], pass_fds=[w], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        raise StepFailed("Xvfb did not start")
    return proc, f":{number}"


class Gui:
    """The accessibility tree of the running MeshLab, and xdotool for the mouse."""

    def __init__(self, pyatspi):
        self.at = pyatspi

    # -- the tree -----------------------------------------------------------
    def app(self):
        desk = self.at.Registry.getDesktop(0)
        desk.clear_cache()
        app = next((a for a in desk if a is not None and a.name.startswith("MeshLab")), None)
        if app is not None:
            app.clear_cache()  # names, states and children as they are now
        return app

    def find(self, role: str, name: str, root=None, *, prefix: bool = False, showing: bool = True):
        """The first accessible with this role and name (or name prefix) under ``root`` (default: MeshLab)."""
        root = root or self.app()
        if root is None:
            return None

        def match(a):
            if a is None or a.getRoleName() != role:
                return False
            ok = a.name.startswith(name) if prefix else a.name == name
            return ok and (not showing or a.getState().contains(self.at.STATE_SHOWING))

        return self.at.findDescendant(root, match, breadth_first=True)

    def children_names(self, acc, role: str = "menu item") -> list[str]:
        return [c.name for c in acc if c is not None and c.getRoleName() == role]

    def centre(self, acc) -> tuple[int, int]:
        e = acc.queryComponent().getExtents(self.at.DESKTOP_COORDS)
        if e.width <= 0 or e.height <= 0:
            raise StepFailed(f"{acc.getRoleName()} {acc.name!r} has no extent on screen")
        return e.x + e.width // 2, e.y + e.height // 2

    def unexpected_windows(self, expected: set[str]) -> list[str]:
        """Showing alerts and dialogs other than the expected ones (MeshLab's warnings, a wrong filter)."""
        app = self.app()
        out = []
        for a in app or []:
            if a is None or not a.getState().contains(self.at.STATE_SHOWING):
                continue
            if a.getRoleName() in ("alert", "dialog", "frame") and a.name not in expected \
                    and not any(a.name.startswith(e) for e in expected):
                texts = [d.name for d in self._descendants(a) if d.getRoleName() == "label" and d.name]
                text = " ".join(" ".join(texts).split())[:300]
                out.append(f"{a.getRoleName()} {a.name!r}" + (f": {text}" if text else ""))
        return out

    def _descendants(self, acc, depth: int = 0):
        if depth > 8:
            return
        for c in acc:
            if c is not None:
                yield c
                yield from self._descendants(c, depth + 1)

    def log_text(self) -> str:
        """MeshLab's log (the text box under the layer dialog)."""
        app = self.app()
        texts = [d for d in self._descendants(app) if d.getRoleName() == "text"] if app is not None else []
        out = []
        for t in texts:
            try:
                q = t.queryText()
                out.append(q.getText(0, q.characterCount))
            except NotImplementedError:
                pass
        return "\n".join(out)

    # -- the mouse ----------------------------------------------------------
    @staticmethod
    def xdotool(*args: str) -> str:
        return subprocess.run(["xdotool", *args], check=True, capture_output=True, text=True).stdout

    def hover(self, acc) -> None:
        x, y = self.centre(acc)
        self.xdotool("mousemove", str(x), str(y))

    def click(self, acc) -> None:
        x, y = self.centre(acc)
        self.xdotool("mousemove", str(x), str(y), "click", "1")


def screenshot(path: Path) -> None:
    subprocess.run(["import", "-window", "root", str(path)], check=True)


def differing_pixels(a: Path, b: Path) -> int:
    """ImageMagick's count of pixels that differ between two pictures."""
    proc = subprocess.run(["compare", "-metric", "AE", str(a), str(b), "null:"], capture_output=True, text=True)
    return int(float(proc.stderr.split()[0]))


def session(frame: Path, shots: Path, menus: dict[str, list[str]]) -> None:
    """Open ``frame`` in MeshLab, apply the segmentation from the menu, and take the three pictures into ``shots``."""
    xvfb, display = start_xvfb()
    procs, log, gui = [xvfb], None, None
    main_windows = {"MeshLab 2020.09", "Project_1"}

    def step(what, probe, timeout=30.0, allowed=main_windows):
        """:func:`wait_for`, and on failure say which other windows are open (a MeshLab warning, a wrong dialog)."""
        try:
            return wait_for(what, probe, timeout)
        except StepFailed as exc:
            bad = gui.unexpected_windows(allowed) if gui is not None else []
            raise StepFailed(f"{exc}" + (f"; open instead: {'; '.join(bad)}" if bad else "")) from None

    def no_other_windows(when, allowed):
        if bad := gui.unexpected_windows(allowed):
            raise StepFailed(f"{when}: unexpected {'; '.join(bad)}")

    try:
        os.environ.update(DISPLAY=display, LIBGL_ALWAYS_SOFTWARE="1", QT_LINUX_ACCESSIBILITY_ALWAYS_ON="1")
        log = tempfile.TemporaryFile("w+")  # MeshLab's own output, shown when a step fails
        procs.append(subprocess.Popen(["meshlab", str(frame)], stdout=log, stderr=subprocess.STDOUT))
        wait_for("MeshLab's main window", lambda: subprocess.run(
            ["xdotool", "search", "--onlyvisible", "--name", "^MeshLab 2020"], capture_output=True).stdout, 90)
        # The accessibility bus is started once MeshLab is up: Qt then connects to it when it appears.
        # Started before MeshLab, Qt 5.15 often registered with the registry before its connection to
        # the bus was up ("Error in contacting registry ... Not connected") and was never seen
        # (measured here: 1 start in 3 to 3 in 4 lost, depending on the load; 0 in 16 this way).
        procs.append(subprocess.Popen(["/usr/libexec/at-spi-bus-launcher", "--launch-immediately"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        wait_for("the accessibility bus", lambda: subprocess.run(
            ["dbus-send", "--session", "--print-reply", "--dest=org.a11y.Bus", "/org/a11y/bus",
             "org.a11y.Bus.GetAddress"], capture_output=True).returncode == 0, 20)
        import pyatspi  # its first use connects this process to the accessibility bus

        gui = Gui(pyatspi)
        main = step("MeshLab in the accessibility tree", lambda: gui.find("frame", "MeshLab 2020.09", prefix=True))
        step(f"{frame.name} opened (MeshLab's log)", lambda: "Opened mesh" in gui.log_text(), 60)
        wid = gui.xdotool("search", "--onlyvisible", "--name", "^MeshLab 2020").split()[0]
        gui.xdotool("windowsize", wid, str(SCREEN[0]), str(SCREEN[1]))
        step("the main window at screen size",
             lambda: main.queryComponent().getExtents(pyatspi.DESKTOP_COORDS).width == SCREEN[0], 10)
        time.sleep(2)  # the 3D view redrawn at the new size

        # every filter of the registry in the Filters submenu of its category
        filters = step("the Filters menu", lambda: gui.find("menu item", "Filters"))
        popup = next(c for c in filters if c.getRoleName() == "popup menu")
        for title, names in menus.items():
            sub = gui.find("menu item", title, popup, showing=False)
            if sub is None:
                raise StepFailed(f"no submenu {title!r} in Filters")
            listed = gui.children_names(next(c for c in sub if c.getRoleName() == "popup menu"))
            if missing := sorted(set(names) - set(listed)):
                raise StepFailed(f"Filters > {title} lacks {missing} (is the bridge plugin installed and current?)")
            print(f"Filters > {title}: {', '.join(sorted(names))}", flush=True)

        # 1. Filters > Quality Measure and Computations, open
        gui.click(filters)
        quality = step(f"Filters > {MENU}", lambda: gui.find("menu item", MENU, popup))
        gui.click(quality)  # opens the submenu (a bare pointer move does not, under Xvfb)
        entry = step(f"{MENU} > {SEGMENT}", lambda: gui.find("menu item", SEGMENT, quality))
        gui.hover(entry)
        time.sleep(1)
        no_other_windows("with the Filters menu open", main_windows)
        screenshot(shots / "meshlab_gui_filters_menu.png")

        # 2. the filter's parameter dialog (MeshLab builds it from the registry's parameters)
        gui.click(entry)
        dialog_windows = main_windows | {SEGMENT[:20]}
        dialog = step(f"the dialog of {SEGMENT!r}", lambda: gui.find("frame", SEGMENT[:20], prefix=True), 20)
        for label in ("Skeleton file", "Inward rays", "Hierarchy", "Filtering", "Intersections"):
            step(f"parameter {label!r} in the dialog",
                 lambda: gui.find("check box", label, dialog) or gui.find("label", label, dialog), 10, dialog_windows)
        apply = step("the dialog's Apply button", lambda: gui.find("push button", "Apply", dialog), 10, dialog_windows)
        gui.xdotool("mousemove", "5", str(SCREEN[1] - 5))  # the pointer off the buttons
        time.sleep(1)
        no_other_windows("with the parameter dialog", dialog_windows)
        screenshot(shots / "meshlab_gui_parameters.png")

        # 3. Apply: MeshLab logs the filter as applied; the mesh shows the part colours
        gui.click(apply)
        applied = f"Applied filter {SEGMENT.split(' (')[0]}"
        step(f"{applied!r} in MeshLab's log", lambda: applied in " ".join(gui.log_text().split()), 120,
             dialog_windows)
        gui.xdotool("mousemove", "5", str(SCREEN[1] - 5))
        time.sleep(3)  # the redraw with the new vertex colours
        no_other_windows("after Apply", dialog_windows)
        screenshot(shots / "meshlab_gui_segmented.png")
        changed = differing_pixels(shots / "meshlab_gui_parameters.png", shots / "meshlab_gui_segmented.png")
        if changed < 0.02 * SCREEN[0] * SCREEN[1]:
            raise StepFailed(f"the segmented picture differs from the parameter one in only {changed} pixels")
        print(f"segmentation applied: {changed} pixels changed", flush=True)
    except StepFailed:
        if log is not None:
            log.seek(0)
            sys.stderr.write("MeshLab's output (last lines):\n" + "".join(log.readlines()[-20:]))
        raise
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print("usage: screenshots_gui.py FRAME.ply OUT_DIR MENUS.json", file=sys.stderr)
        return 2
    frame, out, menus = Path(argv[0]).resolve(), Path(argv[1]), json.loads(Path(argv[2]).read_text())
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out, prefix=".screenshots-") as tmp:
        try:
            session(frame, Path(tmp), menus)
        except StepFailed as exc:
            print(f"screenshots: {exc}; no picture written", file=sys.stderr)
            return 1
        for shot in sorted(Path(tmp).glob("*.png")):  # all three or none
            os.replace(shot, out / shot.name)
            print(f"wrote {out / shot.name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
