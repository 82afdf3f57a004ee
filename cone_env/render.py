"""Rendering of one game with pygame (PettingZoo's renderer; works headless).

``rgb_array`` draws onto an off-screen surface and needs no display. ``human``
opens a window; on a machine without a display set ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any

import numpy as np

from cone_env.core import EVENT_NAMES, BatchGame, Event, StepResult
from cone_env.geometry import apollonius_circle
from cone_env.params import GameParams

__all__ = ["Renderer"]

_BG = (250, 250, 247)
_TSR = (236, 222, 200)
_TARGET = (196, 230, 190)
_WALL = (120, 90, 40)
_CONE = (150, 150, 150)
_DEF = (30, 90, 200)
_ATT = (210, 40, 40)
_SENSE = (240, 170, 170)
_AC = (20, 20, 20)
_TEXT = (30, 30, 30)
_FOOTER = 62
_MARK = {Event.CAPTURE: (30, 90, 200), Event.BREACH: (210, 40, 40), Event.EVASION: (230, 140, 0)}


def _import_pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:  # pragma: no cover - depends on the install
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'rendering needs pygame-ce: pip install "cone-env[render]"'
        ) from e
    return pygame


class Renderer:
    """Draws the cone, target, TSR, capture cone, both players, the attacker's
    sensing disc, the Apollonius circle once the defender is sensed, trails and
    the outcome of past engagements."""

    def __init__(self, params: GameParams, mode: str, fps: int = 30, size: int = 640) -> None:
        self.pg = _import_pygame()
        self.params = params
        self.mode = mode
        self.fps = fps
        p = params
        th = np.linspace(-p.phi, p.phi, 181)
        pts = np.concatenate([[[0.0, 0.0]], p.r_out * np.stack([np.cos(th), np.sin(th)], 1)])
        lo, hi = pts.min(0), pts.max(0)
        span = hi - lo
        pad = 0.06 * span.max()
        lo, span = lo - pad, span + 2 * pad
        self.scale = size / span.max()
        self.w = max(470, round(span[0] * self.scale))
        self.h = max(64, round(span[1] * self.scale)) + _FOOTER
        self._lo = lo
        self._ss = 2  # supersampling factor for smooth edges
        self.window: Any = None
        self.clock: Any = None
        self._font: Any = None
        self._trail_d: deque[np.ndarray] = deque(maxlen=600)
        self._trail_a: deque[np.ndarray] = deque(maxlen=600)
        self._trails_a = [self._trail_a]
        self._marks: deque[tuple[int, np.ndarray]] = deque(maxlen=400)
        self._last_event: str | None = None
        self._static = self._draw_static()

    # world -> supersampled surface pixels (y up)
    def _px(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        s = self.scale * self._ss
        u = (x[:, 0] - self._lo[0]) * s
        v = (self.h - _FOOTER) * self._ss - (x[:, 1] - self._lo[1]) * s
        return np.stack([u, v], 1)

    def _sector(self, r: float, n: int = 181) -> list[tuple[float, float]]:
        th = np.linspace(-self.params.phi, self.params.phi, n)
        pts = np.concatenate([[[0.0, 0.0]], r * np.stack([np.cos(th), np.sin(th)], 1)])
        return [tuple(q) for q in self._px(pts)]

    def _draw_static(self) -> Any:
        pg, p, ss = self.pg, self.params, self._ss
        surf = pg.Surface((self.w * ss, self.h * ss))
        surf.fill(_BG)
        pg.draw.polygon(surf, _TSR, self._sector(p.r_out))
        pg.draw.polygon(surf, _TARGET, self._sector(p.r0))
        cone = self._sector(p.capture_cone_radius)
        pg.draw.lines(surf, _CONE, True, cone, ss)
        for k in (1, -1):
            end = self._px(p.r_out * np.array([np.cos(k * p.phi), np.sin(k * p.phi)]))[0]
            pg.draw.line(surf, _WALL, tuple(self._px(np.zeros(2))[0]), tuple(end), 3 * ss)
        return surf

    def reset(self, game: BatchGame) -> None:
        self._trail_d.clear()
        # one trail per attacker slot (the paper's game has one)
        self._trails_a = [
            deque([game.pos[1 + q, 0].copy()], maxlen=self._trail_a.maxlen)
            for q in range(game.max_active)
        ]
        self._marks.clear()
        self._last_event = None
        self._trail_d.append(game.xd[0].copy())

    def record(self, game: BatchGame, result: StepResult) -> None:
        """Update trails after a world step (called by the env every step)."""
        m = game.max_active
        if result.slot_event is None:  # one slot, or no engagement ended
            events = [int(result.event[0])] + [0] * (m - 1)
            points = [result.event_point[0]] * m
        else:
            events = [int(e) for e in result.slot_event]
            points = list(result.slot_point)
        for q, ev in enumerate(events):
            if ev:
                self._marks.append((ev, points[q].copy()))
                self._trails_a[q].clear()
                self._last_event = EVENT_NAMES[ev]
        self._trail_d.append(game.xd[0].copy())
        for q in range(m):
            self._trails_a[q].append(game.pos[1 + q, 0].copy())

    def render(self, game: BatchGame) -> np.ndarray | None:
        pg, p, ss = self.pg, self.params, self._ss
        surf = self._static.copy()
        rpx = self.scale * ss
        for trail, col in ((self._trail_d, _DEF), *((t, _ATT) for t in self._trails_a)):
            if len(trail) > 1:
                pts = [tuple(q) for q in self._px(np.array(trail))]
                pg.draw.lines(surf, tuple(int(c * 0.5 + 127) for c in col), False, pts, ss)
        for ev, x in self._marks:
            c = self._px(x)[0]
            col = _MARK.get(ev, (120, 120, 120))
            d = 3 * ss
            pg.draw.line(surf, col, (c[0] - d, c[1] - d), (c[0] + d, c[1] + d), ss)
            pg.draw.line(surf, col, (c[0] - d, c[1] + d), (c[0] + d, c[1] - d), ss)
        xd = game.xd[0]
        sensed = game.sensed()
        for q in range(game.max_active):
            if not game.slot_active[q, 0]:
                continue
            xa = game.pos[1 + q, 0]
            ca = tuple(self._px(xa)[0])
            pg.draw.circle(surf, _SENSE, ca, p.rho_a * rpx, 2 * ss)
            if sensed[q]:
                centre, radius = apollonius_circle(xa, xd, p.nu)
                pg.draw.circle(surf, _AC, tuple(self._px(centre)[0]), float(radius) * rpx, ss)
            pg.draw.circle(surf, _ATT, ca, 6 * ss)
        if np.isfinite(p.rho_d):  # the defender's own sensing disc (game option rho_d)
            pg.draw.circle(surf, _DEF, tuple(self._px(xd)[0]), p.rho_d * rpx, ss)
        pg.draw.circle(surf, _DEF, tuple(self._px(xd)[0]), 7 * ss)
        frame = pg.transform.smoothscale(surf, (self.w, self.h))
        self._draw_text(frame, game)
        if self.mode == "human":
            if self.window is None:
                pg.display.init()
                pg.display.set_caption("cone-env: conical target defense")
                self.window = pg.display.set_mode((self.w, self.h))
                self.clock = pg.time.Clock()
            pg.event.pump()
            self.window.blit(frame, (0, 0))
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(frame)), (1, 0, 2)).copy()

    def _draw_text(self, frame: Any, game: BatchGame) -> None:
        pg = self.pg
        if self._font is None:
            pg.font.init()
            self._font = pg.font.Font(None, 20)
            self._small = pg.font.Font(None, 16)
        c = game.running_counts(0)
        n = self.params.num_attackers
        line1 = f"engagement {min(c['engagement'] + 1, n)}/{n}"
        if self._last_event:
            line1 += f"   last: {self._last_event}"
        line2 = (
            f"captures {c['captures']}  breaches {c['breaches']}  "
            f"evasions {c['evasions']}  timeouts {c['timeouts']}"
        )
        frame.blit(self._font.render(line1, True, _TEXT), (8, self.h - _FOOTER + 4))
        frame.blit(self._font.render(line2, True, _TEXT), (8, self.h - _FOOTER + 22))
        # legend: what the colours mean
        x, y = 12, self.h - _FOOTER + 48
        for label, col, kind in (
            ("defender", _DEF, "dot"),
            ("attacker", _ATT, "dot"),
            ("sensing", _SENSE, "ring"),
            ("Apollonius", _AC, "ring"),
            ("capture", _MARK[Event.CAPTURE], "x"),
            ("breach", _MARK[Event.BREACH], "x"),
            ("evasion", _MARK[Event.EVASION], "x"),
        ):
            if kind == "dot":
                pg.draw.circle(frame, col, (x, y), 4)
            elif kind == "ring":
                pg.draw.circle(frame, col, (x, y), 5, 1)
            else:
                pg.draw.line(frame, col, (x - 3, y - 3), (x + 3, y + 3))
                pg.draw.line(frame, col, (x - 3, y + 3), (x + 3, y - 3))
            text = self._small.render(label, True, _TEXT)
            frame.blit(text, (x + 8, y - text.get_height() // 2))
            x += 16 + text.get_width()

    def close(self) -> None:
        if self.window is not None:
            self.pg.display.quit()
            self.window = None
