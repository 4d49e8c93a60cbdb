"""The simulator's window: the front camera, a top-down map, the yaw command, who is flying.

Drawn with pygame-ce (SDL2) from plain data (`View`), so whoever flies, and whatever flies the
drone, draws the same way. World ENU on the map: x along the row to the right, y (left of the
drone's way) up; trails are blue where the policy flew and red where the pilot did, as on the
project's other maps (`world.topdown`).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.teleop.devices import require_pygame
from orchardnav.world.spec import OrchardSpec

AGENT_RGB = (31, 119, 180)
"""The policy's colour (matplotlib's tab:blue, as `world.topdown.AGENT_COLOR`)."""
PILOT_RGB = (214, 39, 40)
"""The pilot's colour (tab:red, as `world.topdown.PILOT_COLOR`)."""
BEHIND_RGB = (255, 165, 0)
BACKGROUND_RGB = (24, 24, 28)
TEXT_RGB = (232, 232, 232)
DIM_RGB = (150, 150, 155)

SIZE = (1000, 600)
"""Window size, px."""
CAMERA_BOX = (20, 20, 540, 540)
"""Where the camera frame is drawn (x, y, width, height), px; scaled to fit, aspect kept."""
PANEL_X, PANEL_W = 580, 400
"""Left edge and width of the panel beside the camera, px."""
MAP_Y, MAP_H = 300, 140
"""Top and height of the map, px."""
MAP_SPAN_M = 30.0
"""Longest stretch of row the map shows at once, m; a longer row scrolls with the drone."""
BEHIND_FACTOR = 0.95
"""Real-time factors below this are shown as "behind real time"."""

HEADLESS_DRIVERS = ("offscreen", "dummy")
"""SDL video drivers that open no window."""


def open_display(size: tuple[int, int] = SIZE, title: str = "orchardnav") -> Any:
    """Initialise ``pygame.display`` (and the font module) and open the window; returns its surface.

    SDL falls back to its window-less ``offscreen`` driver when it finds no window system; that
    is refused unless asked for (``SDL_VIDEODRIVER`` set), so a flight never runs unseen by
    mistake. Every failure is one `OrchardNavError` that says how to run headless.
    """
    pg = require_pygame()
    asked = os.environ.get("SDL_VIDEODRIVER")
    headless = ("to run without a window (nothing shown; the flight and --record run as usual, "
                "e.g. with --pilot sim), set SDL_VIDEODRIVER=dummy")
    if (not asked and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
        # Refused before SDL starts: its fallback, the offscreen driver, would initialise EGL and
        # terminate it on quitting, and with it the EGL display the simulator's camera renders on.
        raise OrchardNavError(f"no display: neither DISPLAY nor WAYLAND_DISPLAY is set; {headless}")
    with _held_stderr() as held:  # the drivers SDL tries print their own complaints
        try:
            pg.display.init()
        except pg.error as exc:
            raise OrchardNavError(f"no display: SDL cannot open a window (SDL_VIDEODRIVER={asked or ''}: "
                                  f"{exc}); {headless}") from None
        driver = pg.display.get_driver()
        if not asked and driver in HEADLESS_DRIVERS:
            pg.display.quit()
            raise OrchardNavError(f"no display: SDL found no window system (it fell back to its {driver!r} "
                                  f"driver; is DISPLAY or WAYLAND_DISPLAY set?); {headless}")
        held.release = True  # a window opens: what the drivers said may matter
    try:
        screen = pg.display.set_mode(size)
    except pg.error as exc:
        pg.display.quit()
        raise OrchardNavError(f"no display: SDL cannot open a {size[0]}×{size[1]} window ({exc}); "
                              f"{headless}") from None
    pg.display.set_caption(title)
    pg.font.init()
    return screen


@dataclass
class View:
    """What one frame of the window shows."""

    frame: np.ndarray
    """(H, W, 3) uint8 RGB front-camera frame."""
    who: str
    """``POLICY`` or ``PILOT``: who flies this tick."""
    who_detail: str
    """A line under it (``you fly``, ``the simulated pilot flies``, …)."""
    binding: str
    """The take-over binding in its current sense (``SPACE: take over`` / ``SPACE: hand back``)."""
    command: float
    """The command that flies, in [-1, 1]; + turns left."""
    pose: tuple[float, float, float]
    """Drone x, y (world ENU, m) and yaw (rad, from +x, + left)."""
    trail: Sequence[tuple[float, float, bool]] = ()
    """Past (x, y, by the pilot) points, world ENU, m."""
    stick: float = math.nan
    """The person's stick while the policy flies, in [-1, 1] (NaN: not shown)."""
    max_yaw_rate_deg: float = 45.0
    """Yaw rate at command ±1, deg/s."""
    progress: tuple[float, float] = (0.0, 1.0)
    """Distance flown along the row and the row's length, m."""
    status: Sequence[str] = ()
    """Lines of text under the map."""
    realtime_factor: float | None = None
    """Sim seconds per wall second lately; None: not paced."""
    paused: bool = False
    banner: str = ""
    """Large text over the camera (the row's outcome); "" for none."""
    help: str = ""
    """The key bindings, along the bottom."""
    alerts: Sequence[str] = field(default_factory=tuple)
    """Short warnings over the camera (a joystick pulled out, …)."""


class Window:
    """The window of ``orchardnav sim fly``.

    Args:
        title: the window's title.
        size: width, height, px.
    """

    def __init__(self, title: str = "orchardnav sim fly", size: tuple[int, int] = SIZE) -> None:
        self.pg = pg = require_pygame()
        self.screen = open_display(size, title)
        self.size = size
        self.fonts = {name: pg.font.Font(None, px) for name, px in
                      (("huge", 88), ("big", 36), ("mid", 26), ("small", 20))}
        self._map: Any = None
        self._map_tf = (0.0, 0.0, 1.0)
        self._row_length = 1.0

    # -- map ---------------------------------------------------------------------------------

    def show_row(self, spec: OrchardSpec, lane: int) -> None:
        """Draw the map's background for flight row ``lane`` of ``spec`` (once per row)."""
        pg = self.pg
        y_c = spec.lane_center_y(lane)
        half_y = 1.25 * spec.row_spacing
        x0, x1 = -3.0, spec.row_length + 3.0
        scale = min(MAP_H / (2 * half_y), PANEL_W / min(MAP_SPAN_M, x1 - x0))  # px per m
        width = max(PANEL_W, int(math.ceil((x1 - x0) * scale)))
        self._map_tf = (x0, y_c + half_y, scale)
        self._row_length = spec.row_length
        surf = pg.Surface((width, MAP_H))
        surf.fill(_rgb(spec.ground.soil_rgb))
        grass = _rgb(spec.ground.grass_rgb)
        for row in range(spec.n_tree_rows):
            _, py = self._px(0.0, row * spec.row_spacing)
            half = spec.ground.grass_strip_width / 2 * scale
            pg.draw.rect(surf, grass, (0, py - half, width, 2 * half))
        lx0, ly = self._px(0.0, y_c)
        lx1, _ = self._px(spec.row_length, y_c)
        pg.draw.line(surf, DIM_RGB, (lx0, ly), (lx1, ly), 1)
        for tree in spec.trees:
            if abs(tree.base[1] - y_c) > half_y + 3.0:
                continue
            for c in tree.canopies:
                cx, cy = self._px(c.center[0], c.center[1])
                rx, ry = c.radii[0] * scale, c.radii[1] * scale
                pg.draw.ellipse(surf, _rgb(c.rgba[:3]), (cx - rx, cy - ry, 2 * rx, 2 * ry))
            for b in tree.branches:
                if b.protruding:
                    pg.draw.line(surf, _rgb(tree.bark_rgba[:3]), self._px(b.start[0], b.start[1]),
                                 self._px(b.end[0], b.end[1]), 2)
            pg.draw.circle(surf, _rgb(tree.bark_rgba[:3]), self._px(*tree.base),
                           max(2, int(tree.trunk_radius * scale)))
        self._map = surf

    def _px(self, x: float, y: float) -> tuple[int, int]:
        """World ENU (x, y), m → pixel in the map's background surface."""
        x0, y_top, s = self._map_tf
        return int(round((x - x0) * s)), int(round((y_top - y) * s))

    def _draw_map(self, view: View, top: int) -> None:
        pg, screen = self.pg, self.screen
        if self._map is None:
            pg.draw.rect(screen, DIM_RGB, (PANEL_X, top, PANEL_W, MAP_H), 1)
            return
        x, y, yaw = view.pose
        dx, _ = self._px(x, y)
        left = 0 if self._map.get_width() <= PANEL_W else dx - PANEL_W // 3
        left = max(0, min(self._map.get_width() - PANEL_W, left))
        area = screen.subsurface((PANEL_X, top, PANEL_W, MAP_H))
        area.blit(self._map, (0, 0), (left, 0, PANEL_W, MAP_H))
        pts = [(self._px(px, py), pilot) for px, py, pilot in view.trail]
        run: list[tuple[int, int]] = []
        for i, (p, pilot) in enumerate(pts):
            run.append((p[0] - left, p[1]))
            last = i == len(pts) - 1 or pts[i + 1][1] != pilot
            if last:
                if len(run) > 1:
                    pg.draw.lines(area, PILOT_RGB if pilot else AGENT_RGB, False, run, 2)
                run = [run[-1]]
        cx, cy = dx - left, self._px(x, y)[1]
        fwd, side = (math.cos(yaw), -math.sin(yaw)), (math.sin(yaw), math.cos(yaw))
        nose = (cx + 10 * fwd[0], cy + 10 * fwd[1])
        tail_l = (cx - 6 * fwd[0] + 6 * side[0], cy - 6 * fwd[1] + 6 * side[1])
        tail_r = (cx - 6 * fwd[0] - 6 * side[0], cy - 6 * fwd[1] - 6 * side[1])
        pg.draw.polygon(area, (255, 255, 255), (nose, tail_l, tail_r))
        pg.draw.polygon(area, (0, 0, 0), (nose, tail_l, tail_r), 1)
        pg.draw.rect(screen, DIM_RGB, (PANEL_X, top, PANEL_W, MAP_H), 1)
        done, length = view.progress
        frac = max(0.0, min(1.0, done / length)) if length > 0 else 0.0
        pg.draw.rect(screen, DIM_RGB, (PANEL_X, top + MAP_H + 4, PANEL_W, 4))
        pg.draw.rect(screen, TEXT_RGB, (PANEL_X, top + MAP_H + 4, int(PANEL_W * frac), 4))

    # -- frames ------------------------------------------------------------------------------

    def _text(self, text: str, font: str, rgb: tuple[int, int, int], pos: tuple[int, int],
              anchor: str = "topleft", surface: Any = None) -> Any:
        img = self.fonts[font].render(text, True, rgb)
        rect = img.get_rect(**{anchor: pos})
        (surface or self.screen).blit(img, rect)
        return rect

    def draw(self, view: View) -> None:
        """Draw one frame and show it."""
        pg, screen = self.pg, self.screen
        screen.fill(BACKGROUND_RGB)
        self._draw_camera(view)
        pilot = view.who == "PILOT"
        colour = PILOT_RGB if pilot else AGENT_RGB
        pg.draw.rect(screen, colour, (PANEL_X, 20, PANEL_W, 120), border_radius=8)
        self._text(view.who, "huge", (255, 255, 255), (PANEL_X + PANEL_W // 2, 66), "center")
        self._text(view.who_detail, "mid", (255, 255, 255), (PANEL_X + PANEL_W // 2, 118), "center")
        self._text(view.binding, "big", TEXT_RGB, (PANEL_X, 156))
        self._draw_yaw(view, 206)
        self._draw_map(view, MAP_Y)
        y = MAP_Y + MAP_H + 16
        for line in view.status:
            self._text(line, "small", TEXT_RGB, (PANEL_X, y))
            y += 22
        if view.realtime_factor is not None and view.realtime_factor >= BEHIND_FACTOR:
            self._text(f"real time {view.realtime_factor:.2f}×", "small", DIM_RGB, (PANEL_X, y))
        elif view.realtime_factor is None:
            self._text("not paced: as fast as it steps", "small", DIM_RGB, (PANEL_X, y))
        self._text(view.help, "small", DIM_RGB, (20, self.size[1] - 30))
        pg.display.flip()

    def _draw_camera(self, view: View) -> None:
        pg, screen = self.pg, self.screen
        frame = np.ascontiguousarray(view.frame, dtype=np.uint8)
        h, w = frame.shape[:2]
        bx, by, bw, bh = CAMERA_BOX
        k = min(bw / w, bh / h)
        size = (int(w * k), int(h * k))
        img = pg.image.frombuffer(frame.tobytes(), (w, h), "RGB")
        img = pg.transform.scale(img, size)
        rect = img.get_rect(center=(bx + bw // 2, by + bh // 2))
        screen.blit(img, rect)
        top = rect.top + 10
        if view.realtime_factor is not None and view.realtime_factor < BEHIND_FACTOR:
            self._shaded(f"behind real time: {view.realtime_factor:.2f}×", "big", BEHIND_RGB,
                         (rect.centerx, top + 20))
            top += 46
        for alert in view.alerts:
            self._shaded(alert, "mid", BEHIND_RGB, (rect.centerx, top + 14))
            top += 32
        if view.paused:
            shade = pg.Surface(size, pg.SRCALPHA)
            shade.fill((0, 0, 0, 140))
            screen.blit(shade, rect)
            self._text("PAUSED", "huge", (255, 255, 255), rect.center, "center")
            self._text("P: go on", "mid", TEXT_RGB, (rect.centerx, rect.centery + 60), "center")
        if view.banner:
            self._shaded(view.banner, "big", (255, 255, 255), (rect.centerx, rect.bottom - 40))

    def _shaded(self, text: str, font: str, rgb: tuple[int, int, int], center: tuple[int, int]) -> None:
        """Text on a dark box, centred at ``center``."""
        img = self.fonts[font].render(text, True, rgb)
        rect = img.get_rect(center=center)
        box = self.pg.Surface(rect.inflate(16, 8).size, self.pg.SRCALPHA)
        box.fill((0, 0, 0, 170))
        self.screen.blit(box, rect.inflate(16, 8))
        self.screen.blit(img, rect)

    def _draw_yaw(self, view: View, top: int) -> None:
        pg, screen = self.pg, self.screen
        self._text("yaw command", "small", DIM_RGB, (PANEL_X, top))
        self._text("L", "small", DIM_RGB, (PANEL_X, top + 22))
        self._text("R", "small", DIM_RGB, (PANEL_X + PANEL_W, top + 22), "topright")
        bar = pg.Rect(PANEL_X + 18, top + 20, PANEL_W - 36, 28)
        half = bar.width / 2
        mid = bar.centerx
        pg.draw.rect(screen, (50, 50, 56), bar)
        c = max(-1.0, min(1.0, view.command))
        end = mid - c * half  # + turns left: the bar grows to the left
        colour = PILOT_RGB if view.who == "PILOT" else AGENT_RGB
        pg.draw.rect(screen, colour, (min(mid, end), bar.top, abs(end - mid), bar.height))
        pg.draw.line(screen, TEXT_RGB, (mid, bar.top - 3), (mid, bar.bottom + 3), 1)
        if math.isfinite(view.stick):
            sx = mid - max(-1.0, min(1.0, view.stick)) * half
            pg.draw.line(screen, PILOT_RGB, (sx, bar.top - 5), (sx, bar.bottom + 5), 3)
        rate = c * view.max_yaw_rate_deg
        way = "left" if rate > 0 else ("right" if rate < 0 else "straight")
        self._text(f"{c:+.2f} = {abs(rate):.0f} °/s {way}", "mid", TEXT_RGB, (PANEL_X + 18, top + 54))
        if math.isfinite(view.stick):
            self._text(f"stick {view.stick:+.2f}", "small", PILOT_RGB,
                       (PANEL_X + PANEL_W - 18, top + 58), "topright")

    def draw_calibration(self, prompt: str, step: int, steps: int, axes: list[float]) -> None:
        """One frame of the gamepad calibration: the step, its prompt and every axis live."""
        pg, screen = self.pg, self.screen
        screen.fill(BACKGROUND_RGB)
        self._text(f"gamepad calibration: step {min(step + 1, steps)} of {steps}", "big", TEXT_RGB, (30, 30))
        y = 90
        for line in _wrap(prompt, 60):
            self._text(line, "mid", (255, 255, 255), (30, y))
            y += 32
        y += 20
        for i, v in enumerate(axes):
            self._text(f"axis {i}", "small", DIM_RGB, (30, y + 4))
            bar = pg.Rect(110, y, 500, 22)
            pg.draw.rect(screen, (50, 50, 56), bar)
            x = bar.centerx + max(-1.0, min(1.0, v)) * bar.width / 2
            pg.draw.line(screen, PILOT_RGB, (x, bar.top), (x, bar.bottom), 4)
            self._text(f"{v:+.3f}", "small", TEXT_RGB, (630, y + 4))
            y += 30
        self._text("Esc: cancel", "small", DIM_RGB, (30, self.size[1] - 30))
        pg.display.flip()

    def save(self, path: str | Path) -> Path:
        """The window's last frame as a PNG; returns the path."""
        path = Path(path)
        self.pg.image.save(self.screen, str(path))
        return path

    def close(self) -> None:
        """Close the window (``pygame.display`` and the font module are shut down)."""
        self.pg.font.quit()
        self.pg.display.quit()


class _Held:
    release = False
    """Write what was held back to stderr at the end."""


@contextlib.contextmanager
def _held_stderr() -> Iterator[_Held]:
    """Hold back what C libraries write to file descriptor 2; written out at the end only if
    ``release`` was set (an error of ours then stays the one line)."""
    held = _Held()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to hold
        yield held
        return
    with tempfile.TemporaryFile() as buf:
        sys.stderr.flush()
        os.dup2(buf.fileno(), 2)
        try:
            yield held
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            if held.release:
                buf.seek(0)
                text = buf.read()
                if text:
                    os.write(2, text)


def _rgb(c: Sequence[float]) -> tuple[int, int, int]:
    """A colour in [0, 1] as 0–255."""
    return tuple(int(round(255 * max(0.0, min(1.0, float(v))))) for v in c[:3])  # type: ignore[return-value]


def _wrap(text: str, width: int) -> list[str]:
    """``text`` in lines of at most ``width`` characters, broken at spaces."""
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return [*lines, line] if line else lines
