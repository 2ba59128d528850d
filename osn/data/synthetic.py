"""Synthetic stereo videos with exact, dense ground truth, made on the fly.

random_dot: Julesz random-dot stereo, moving fronto-parallel shapes over a background plane.
driving:    a KITTI-like street ray cast in numpy from a rectified pair moving forward (disparity = f*B/Z), as hard
            as real driving where real driving is hard: a plain sky, faint plaster, thin posts, glossy cars, and
            two cameras each with its own exposure, white balance and noise, vignetting and motion blur.
seasons:    the same street and camera path under spring, dawn and night light, one after the other
            (the paper's Synthia experiment, §5.2).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .frame import Frame, FrameSequence

CONDITIONS = ("spring", "dawn", "night")


def random_dot(*, frames: int = 100, height: int = 128, width: int = 256, max_disp: int | None = None,
               seed: int = 0, static: bool = False) -> FrameSequence:
    """Julesz dots on a background plane and 3-5 moving discs and rectangles, each at its own integer disparity.

    Each view is drawn layer by layer, far to near (a z-buffer); the right view looks each layer up at x + d, which
    is the left view forward-warped by the ground truth without the holes. noc: the right view shows the same layer.
    """
    max_disp = max_disp or max(4, width // 8)
    rng = np.random.default_rng(seed)
    period = width + max_disp + 1                                   # no dot pattern repeats within a search range
    background = dict(d0=max(1, round(0.15 * max_disp)), amp=0.0, kind="all")
    shapes = [dict(d0=rng.uniform(0.35, 0.95) * max_disp, amp=rng.uniform(0, 0.1) * max_disp,
                   kind=rng.choice(["rect", "disc"]), cx=rng.uniform(0.2, 0.8) * width,
                   cy=rng.uniform(0.25, 0.75) * height, rx=rng.uniform(0.08, 0.2) * width,
                   ry=rng.uniform(0.15, 0.35) * height, ax=rng.uniform(0.05, 0.2) * width,
                   ay=rng.uniform(0, 0.15) * height, w=rng.uniform(0.02, 0.08), phase=rng.uniform(0, 6.3, 3))
              for _ in range(int(rng.integers(3, 6)))]
    layers = [background] + shapes
    textures = (rng.random((len(layers), height, period)) < 0.5).astype(np.float32)
    ys, xs = np.mgrid[0:height, 0:width]

    def load(i: int) -> Frame:
        t = 0 if static else i
        state = []
        for k, layer in enumerate(layers):
            if layer["kind"] == "all":
                state.append((k, layer["d0"], 0.0, 0.0, 0, 0))
                continue
            ph = layer["phase"]
            d = int(np.clip(round(layer["d0"] + layer["amp"] * np.sin(layer["w"] * t + ph[2])),
                            background["d0"] + 1, max_disp))
            cx = layer["cx"] + layer["ax"] * np.sin(layer["w"] * t + ph[0])
            cy = layer["cy"] + layer["ay"] * np.sin(0.7 * layer["w"] * t + ph[1])
            state.append((k, d, cx, cy, round(cx - layer["cx"]), round(cy - layer["cy"])))
        state.sort(key=lambda s: s[1])                              # far to near: later layers overwrite

        def view(right: bool):
            image, ident = np.zeros((height, width), np.float32), np.full((height, width), -1)
            for k, d, cx, cy, ox, oy in state:
                x = xs + d if right else xs                         # the left-view column this pixel sees
                layer = layers[k]
                if layer["kind"] == "all":
                    inside = np.ones_like(xs, dtype=bool)
                elif layer["kind"] == "rect":
                    inside = (np.abs(x - cx) <= layer["rx"]) & (np.abs(ys - cy) <= layer["ry"])
                else:
                    inside = ((x - cx) / layer["rx"]) ** 2 + ((ys - cy) / layer["ry"]) ** 2 <= 1
                dots = textures[k][(ys - oy) % height, (x - ox) % period]
                image = np.where(inside, dots, image)
                ident = np.where(inside, k, ident)
            return image, ident

        left, left_id = view(False)
        right, right_id = view(True)
        disp = np.zeros((height, width), np.float32)
        for k, d, *_ in state:
            disp[left_id == k] = d
        target = xs - disp.astype(int)
        noc = (target >= 0) & (right_id[ys, np.clip(target, 0, width - 1)] == left_id)
        return Frame(left=np.repeat(left[:, :, None], 3, 2), right=np.repeat(right[:, :, None], 3, 2), disp=disp,
                     valid=np.ones_like(noc), noc=noc, name=f"random_dot/{i:06d}")

    return FrameSequence(frames, load)


def driving(*, frames: int = 100, height: int = 128, width: int = 256, max_disp: int | None = None,
            seed: int = 0, sparse: bool = False) -> FrameSequence:
    """A KITTI-like street in daylight, driven forward at 0.8 m per frame: a three-lane road, kerbs, sidewalks of
    worn slabs, brick and plaster facades with windows, street lamps and thin sign posts, two cars ahead and
    oncoming ones (glossy: they mirror the sky and the sun, differently in each view), a plain sky (unknown ground
    truth: Z is infinite). Each camera has its own auto exposure and white balance, and both vignetting, motion blur
    over the exposure and sensor noise: the right view is not the left one warped.

    KITTI's camera as the network sees it: its 1242x375 frame squeezed to height x width (horizontal focal 0.581 *
    width px, vertical 1.924 * height px), baseline 0.54 m (less if max_disp asks for it), disparity = focal * B / Z
    of what is drawn (the middle of the exposure). sparse=True keeps the ground truth only where ~64 Velodyne-like
    scan lines hit (a few percent of the pixels).
    """
    street = _Street(height=height, width=width, max_disp=max_disp or max(4, width // 8), seed=seed, frames=frames)
    return FrameSequence(frames, lambda i: street.frame(i, _LIGHTS["spring"], sparse=sparse, name=f"driving/{i:06d}"))


def seasons(*, frames_per_condition: int = 100, height: int = 128, width: int = 256, max_disp: int | None = None,
            seed: int = 0, sparse: bool = False) -> FrameSequence:
    """3 x frames_per_condition frames: the driving street and path in spring, then at dawn (low orange sun, long
    shadows, haze), then at night (dark, noisy, headlight cones, street lamps, lit windows, glare); frame.condition
    says which. The geometry, and so the ground truth, is the same in all three."""
    street = _Street(height=height, width=width, max_disp=max_disp or max(4, width // 8), seed=seed,
                     frames=frames_per_condition)

    def load(i: int) -> Frame:
        condition, t = CONDITIONS[i // frames_per_condition], i % frames_per_condition
        frame = street.frame(t, _LIGHTS[condition], sparse=sparse, name=f"seasons/{condition}/{t:06d}",
                             noise_seed=i)
        frame.condition = condition
        return frame

    return FrameSequence(3 * frames_per_condition, load)


@dataclass
class _Light:
    sun: tuple            # direction towards the sun (x right, y up, z forward)
    sun_rgb: tuple
    ambient: tuple
    sky_top: tuple
    sky_horizon: tuple
    shadow: float         # 1: no direct light in shadow
    haze: float           # veil of horizon-coloured light: lower contrast
    noise: float          # sensor noise sigma
    blur: float           # metres driven while the shutter is open: motion blur
    night: bool = False   # headlights, street lamps, lit windows, glare


_LIGHTS = {
    "spring": _Light((-0.55, 0.7, 0.45), (1.0, 0.97, 0.9), (0.42, 0.46, 0.55), (0.33, 0.52, 0.88),
                     (0.78, 0.86, 0.95), 0.85, 0.0, 0.008, 0.05),
    "dawn": _Light((-0.45, 0.16, 0.88), (1.0, 0.58, 0.32), (0.3, 0.26, 0.34), (0.22, 0.26, 0.5),
                   (1.0, 0.62, 0.42), 0.7, 0.12, 0.014, 0.1),
    "night": _Light((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (0.03, 0.035, 0.06), (0.01, 0.012, 0.03),
                    (0.05, 0.05, 0.08), 0.0, 0.0, 0.035, 0.3, night=True),
}
# each camera's own auto exposure and white balance: sigma of the log gain, overall and per colour channel
_EXPOSURE, _WHITE_BALANCE = 0.03, 0.015
_SKY, _ROAD, _WALK, _KERB, _FACADE, _POLE, _CAR = range(7)


class _Street:
    """One procedural street (metres; x right, y up, z forward) ray cast from cameras at height 1.65 m; KITTI's
    width of street, so that the leftmost columns (which a matcher searching w/4 px cannot match) see mostly road."""
    H_CAM, SPEED, LANE = 1.65, 0.8, 1.75       # camera height, m per frame (10 fps, ~29 km/h), ego lane centre
    KERBS, KERB_H, WALLS = (-7.4, 3.9), 0.15, (-15.0, 8.5)     # x of the kerbs and facades: three lanes, walks
    # (x left, x right, radius, height, spacing) of the street lamps and of the thin sign posts
    POLES = ((-7.9, 4.4, 0.1, 6.0, 22.0), (-7.7, 4.15, 0.03, 2.6, 17.0))
    POLE_R, POLE_H = POLES[0][2:4]
    FAR = 400.0                                 # walls end here; the blocks reach 500 m past the last frame

    def __init__(self, *, height, width, max_disp, seed, frames):
        self.h, self.w, self.seed = height, width, seed
        # KITTI's frame (721.5 px focal at 1242 x 375 px) squeezed to height x width, as the network sees KITTI
        self.f, self.fy = 0.581 * width, 1.924 * height
        self.cx, self.cy = (width - 1) / 2, 0.46 * (height - 1)
        self.dx = ((np.arange(width) - self.cx) / self.f).astype(np.float32)     # (W,) ray x per unit z
        self.dy = ((self.cy - np.arange(height)) / self.fy).astype(np.float32)   # (H,) ray y per unit z
        self.grid = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
        corner = np.hypot(self.cx, max(self.cy, height - 1 - self.cy))
        self.vignette = (1 - 0.25 * (np.hypot(self.grid[0] - self.cx, self.grid[1] - self.cy) / corner) ** 2)[..., None]
        # the nearest things in view: sidewalk at the bottom row, a post to the side, a car 7 m ahead
        side = min(abs(x - self.LANE) - r for *xs, r, _, _ in self.POLES for x in xs)
        per_metre = self.f * max(-self.dy[-1] / (self.H_CAM - self.KERB_H), self.dx[-1] / side, 1 / 7.0)
        self.baseline = min(0.54, 0.95 * max_disp / per_metre)     # KITTI's 0.54 m unless max_disp asks less
        sides = [self._blocks(seed, side, frames * self.SPEED + 500) for side in (0, 1)]
        self.blocks = {key: np.stack([b[key] for b in sides]) for key in sides[0]}     # each (2, n, ...): left, right
        rng = np.random.default_rng([seed, 2])
        self.pole_z0 = rng.uniform(0, 1, (len(self.POLES), 2)) * np.float32([[p[4]] for p in self.POLES])
        palette = np.array([[0.6, 0.08, 0.06], [0.1, 0.2, 0.5], [0.85, 0.85, 0.82], [0.55, 0.56, 0.58],
                            [0.06, 0.06, 0.07], [0.12, 0.35, 0.2], [0.75, 0.6, 0.2]])
        self.cars = [dict(x=self.LANE, gap=13.0, amp=4.0, period=160.0, rear=True),
                     dict(x=self.LANE, gap=36.0, amp=7.0, period=230.0, rear=True),
                     dict(x=-self.LANE, start=70.0, closing=2.2, loop=230.0, rear=False),
                     dict(x=-self.LANE, start=70.0, closing=2.0, loop=230.0, rear=False, offset=120.0)]
        for car in self.cars:
            car.update(rgb=palette[rng.integers(len(palette))] * rng.uniform(0.85, 1.1), phase=rng.uniform(0, 6.3),
                       width=rng.uniform(1.7, 1.9), tall=rng.uniform(1.4, 1.6), long=rng.uniform(3.9, 4.6))

    @staticmethod
    def _blocks(seed, side, length):
        """Buildings along one side; row k of the draws is block k's, so a longer street only adds blocks."""
        n = int(length / 8) + 20
        u = np.random.default_rng([seed, side]).random((n, 7)).astype(np.float32)
        colours = np.float32([[0.55, 0.27, 0.2], [0.72, 0.66, 0.55], [0.6, 0.6, 0.58], [0.78, 0.72, 0.6],
                              [0.45, 0.3, 0.25], [0.7, 0.55, 0.45]])
        return dict(starts=np.concatenate([[-80.0], -80.0 + np.cumsum(8 + 20 * u[:-1, 0])]).astype(np.float32),
                    tall=6 + 16 * u[:, 1], brick=u[:, 2] < 0.5, cell=2.4 + 0.8 * u[:, 3], floor=2.8 + 0.6 * u[:, 4],
                    rgb=colours[(u[:, 5] * len(colours)).astype(int)] * (0.85 + 0.25 * u[:, 6:7]))

    def frame(self, t: int, light: _Light, *, sparse: bool, name: str, noise_seed: int | None = None) -> Frame:
        cam_z = self.SPEED * t
        rng = np.random.default_rng([self.seed, t if noise_seed is None else noise_seed])
        gains = np.exp(_EXPOSURE * rng.standard_normal((2, 1)) + _WHITE_BALANCE * rng.standard_normal((2, 3)))
        cars = [self._car_box(car, t, cam_z) for car in self.cars]
        left, depth = self.render(self.LANE, cam_z, cars, light, rng, gains[0])
        right, depth_r = self.render(self.LANE + self.baseline, cam_z, cars, light, rng, gains[1])
        fb = self.f * self.baseline
        disp, disp_r = fb / depth, fb / depth_r                     # sky: Z = inf, disparity 0, marked unknown
        valid = np.isfinite(depth)
        target = np.arange(self.w)[None, :] - disp
        lo = np.clip(np.floor(target).astype(int), 0, self.w - 1)
        rows = np.arange(self.h)[:, None]
        match = np.minimum(np.abs(disp_r[rows, lo] - disp), np.abs(disp_r[rows, np.minimum(lo + 1, self.w - 1)] - disp))
        noc = valid & (target >= 0) & (target <= self.w - 1) & (match < 0.75)
        if sparse:
            scan = self._scan_lines(np.random.default_rng([self.seed, t, 1]))
            scan &= disp > fb / 80.0                                # no returns beyond 80 m
            valid, noc = valid & scan, noc & scan
        disp = np.where(valid, disp, np.nan).astype(np.float32)
        return Frame(left=left, right=right, disp=disp, valid=valid, noc=noc, name=name, focal=self.f,
                     baseline=self.baseline)

    def _car_box(self, car, t, cam_z):
        if "gap" in car:
            z = cam_z + car["gap"] + car["amp"] * np.sin(2 * np.pi * t / car["period"] + car["phase"])
        else:
            z = cam_z + car["start"] - (car["closing"] * t + car.get("offset", 0.0)) % car["loop"]
        lo = np.array([car["x"] - car["width"] / 2, 0.0, z - car["long"] / 2])
        return lo, lo + [car["width"], car["tall"], car["long"]], car

    def _scan_lines(self, rng):
        """Pixels hit by a 64-beam Velodyne (+2 to -24.8 deg) sampled to a few percent of the image."""
        step = max(1.0, 64 / (0.05 * self.h))
        mask = np.zeros((self.h, self.w), bool)
        for elevation in np.deg2rad(np.linspace(2.0, -24.8, 64)):
            x = np.arange(rng.uniform(0, step), self.w, step)
            y = np.round(self.cy - self.fy * np.tan(elevation) * np.sqrt(1 + ((x - self.cx) / self.f) ** 2))
            keep = (y >= 0) & (y < self.h) & (rng.random(x.size) > 0.05)
            mask[y[keep].astype(int), np.round(x[keep]).astype(int).clip(0, self.w - 1)] = True
        return mask

    def render(self, cam_x, cam_z, cars, light, rng, gain):
        """(H, W, 3) image and (H, W) depth Z (inf for sky); rays x = dx*t, y = dy*t, z = t. The camera: its
        exposure and white balance (gain, (3,)), vignetting, motion blur, sensor noise, 8 bits."""
        h_cam, dx, dy = self.H_CAM, self.dx[None, :], self.dy[:, None]
        inf = np.float32(np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            down = np.where(dy < 0, -1.0 / dy, inf)                 # t per metre of descent, (H, 1)
            t_road = h_cam * down
            x_road = cam_x + t_road * dx
            left_kerb, right_kerb = self.KERBS
            best = np.where((x_road >= left_kerb) & (x_road <= right_kerb), t_road, inf)
            mat = np.where(np.isfinite(best), _ROAD, _SKY).astype(np.int8)
            t_walk = (h_cam - self.KERB_H) * down
            x_walk = cam_x + t_walk * dx
            hit = ((x_walk < left_kerb) | (x_walk > right_kerb)) & (t_walk < best)
            best, mat = np.where(hit, t_walk, best), np.where(hit, _WALK, mat)
            side = (dx[0] > 0).astype(int)                           # (W,): which wall/kerb a column looks at
            for material, right_x, left_x in ((_KERB, *self.KERBS[::-1]), (_FACADE, *self.WALLS[::-1])):
                t = (np.where(dx > 0, right_x, left_x) - cam_x) / dx
                t = np.where(t > 0, t, inf)
                y = h_cam + t * dy
                if material == _KERB:
                    hit = (y >= 0) & (y <= self.KERB_H) & (t < best)
                else:
                    t_wall, z_wall = t[0], cam_z + t[0]
                    block = self._block(side, z_wall)                             # (W,)
                    hit = (y <= self.blocks["tall"][side, block]) & (t < best) & (t < self.FAR)
                best, mat = np.where(hit, t, best), np.where(hit, material, mat)
            obj = np.full(best.shape, -1, np.int16)
            face = np.full(best.shape, -1, np.int8)
            poles = self._poles(cam_z)
            for k, pole in enumerate(poles):
                self._pole(cam_x, cam_z, k, pole, best, mat, obj)
            for k, (lo, hi, _) in enumerate(cars):
                self._box(cam_x, cam_z, k, lo, hi, best, mat, obj, face)
        image = self._shade(cam_x, cam_z, best, mat, obj, face, poles, cars, light, (z_wall, t_wall, side, block))
        image = image * (1 - light.haze) + light.haze * np.float32(light.sky_horizon)
        image = self._motion_blur(image * (self.vignette * np.float32(gain)), best, light.blur)
        image = np.clip(image + light.noise * rng.standard_normal(image.shape, dtype=np.float32), 0, 1)
        return (np.round(image * 255) / 255).astype(np.float32), best

    def _motion_blur(self, image, depth, travel):
        """The image averaged over the exposure, while the camera drives `travel` m forward: each pixel smeared
        along its flow away from the principal point, (x - cx) * travel / Z px (the ground truth: mid-exposure)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(np.isfinite(depth), travel / depth, 0).astype(np.float32)
        u, v = (self.grid[0] - self.cx) * scale, (self.grid[1] - self.cy) * scale
        taps = (-1 / 3, 0.0, 1 / 3)                                  # the middles of three thirds of the exposure
        return sum(cv2.remap(image, self.grid[0] + s * u, self.grid[1] + s * v, cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE) for s in taps) / np.float32(len(taps))

    def _poles(self, cam_z):
        """(x, z, radius, height) of the lamps and posts ahead of the camera, up to 150 m or where they are a
        fifth of a pixel wide."""
        poles = []
        for (*xs, r, top, gap), z0s in zip(self.POLES, self.pole_z0):
            reach = min(150.0, 10 * r * self.f)
            for x, z0 in zip(xs, z0s):
                first = z0 + gap * np.ceil((cam_z + 1.0 - z0) / gap)
                poles += [(x, z, r, top) for z in np.arange(first, cam_z + reach, gap)]
        return poles

    def _pole(self, cam_x, cam_z, k, pole, best, mat, obj):
        """A vertical cylinder: its hit t depends on the column only."""
        xp, zp, r, top = pole
        c0, c1 = self._columns(cam_x, cam_z, xp - r, xp + r, zp - r, zp + r)
        if c0 >= c1:
            return
        dx = self.dx[c0:c1]
        ox, oz = cam_x - xp, cam_z - zp
        a, b, c = dx * dx + 1, 2 * (dx * ox + oz), ox * ox + oz * oz - r * r
        disc = b * b - 4 * a * c
        t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)[None, :]
        y = self.H_CAM + t * self.dy[:, None]
        hit = (y >= self.KERB_H) & (y <= top) & (t > 0) & (t < best[:, c0:c1])
        best[:, c0:c1] = np.where(hit, t, best[:, c0:c1])
        mat[:, c0:c1] = np.where(hit, _POLE, mat[:, c0:c1])
        obj[:, c0:c1] = np.where(hit, k, obj[:, c0:c1])

    def _columns(self, cam_x, cam_z, x0, x1, z0, z1):
        """The image columns [c0, c1) that an x-z rectangle in front of the camera can cover."""
        z_near, z_far = max(z0 - cam_z, 0.5), z1 - cam_z
        if z_far <= 0.5:
            return 0, 0
        xs = [(x - cam_x) / z for x in (x0, x1) for z in (z_near, z_far)]
        return (max(int(np.searchsorted(self.dx, min(xs))) - 1, 0),
                min(int(np.searchsorted(self.dx, max(xs), "right")) + 1, self.w))

    def _box(self, cam_x, cam_z, k, lo, hi, best, mat, obj, face):
        """Slab test inside the box's screen rectangle; face records the slab (0 x, 1 y, 2 z) each pixel entered."""
        c0, c1 = self._columns(cam_x, cam_z, lo[0], hi[0], lo[2], hi[2])
        z_near, z_far = max(lo[2] - cam_z, 0.5), hi[2] - cam_z
        ys = [(y - self.H_CAM) / z for y in (lo[1], hi[1]) for z in (z_near, z_far)]
        r0 = max(int(np.searchsorted(-self.dy, -max(ys))) - 1, 0)
        r1 = min(int(np.searchsorted(-self.dy, -min(ys), "right")) + 1, self.h)
        if c0 >= c1 or r0 >= r1:
            return
        dx, dy = self.dx[None, c0:c1], self.dy[r0:r1, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.sort(np.stack(np.broadcast_arrays((lo[0] - cam_x) / dx, (hi[0] - cam_x) / dx)), 0)
            ty = np.sort(np.stack(np.broadcast_arrays((lo[1] - self.H_CAM) / dy, (hi[1] - self.H_CAM) / dy)), 0)
        tz = np.array([lo[2] - cam_z, hi[2] - cam_z])
        shape = (r1 - r0, c1 - c0)
        near = np.stack([np.broadcast_to(tx[0], shape), np.broadcast_to(ty[0], shape), np.full(shape, tz[0])])
        t_in = near.max(0)
        t_out = np.minimum(np.minimum(np.broadcast_to(tx[1], shape), np.broadcast_to(ty[1], shape)), tz[1])
        window = best[r0:r1, c0:c1]
        hit = (t_in <= t_out) & (t_in > 0.3) & (t_in < window)
        best[r0:r1, c0:c1] = np.where(hit, t_in, window)
        mat[r0:r1, c0:c1] = np.where(hit, _CAR, mat[r0:r1, c0:c1])
        obj[r0:r1, c0:c1] = np.where(hit, k, obj[r0:r1, c0:c1])
        face[r0:r1, c0:c1] = np.where(hit, near.argmax(0), face[r0:r1, c0:c1])

    def _shade(self, cam_x, cam_z, best, mat, obj, face, poles, cars, light, walls):
        """(H, W, 3) radiance; colours are computed channel-first, (3, n), for speed."""
        f, h_cam = self.f, self.H_CAM
        image = np.empty((3, self.h * self.w), np.float32)
        sun = (np.array(light.sun) / np.linalg.norm(light.sun)).astype(np.float32)
        flat_mat = mat.ravel()
        for material in np.unique(flat_mat):
            idx = np.flatnonzero(flat_mat == material)
            rows, cols = np.divmod(idx, self.w)
            dx, dy = self.dx[cols], self.dy[rows]
            if material == _SKY:
                _put(image, idx, self._sky(dx, dy, light))
                continue
            t = best.ravel()[idx]
            x, y, z = cam_x + t * dx, h_cam + t * dy, cam_z + t
            px = f / t                                              # screen px per metre across, facing the camera
            emit = None
            normal = np.zeros((3, idx.size), np.float32)
            if material in (_ROAD, _WALK):
                normal[1] = 1
                along = self.fy / t * (h_cam - y) / t               # px per metre along z on the ground
                albedo = self._road(x, z, px, along) if material == _ROAD else self._walk(x, z, px, along)
            elif material == _KERB:
                normal[0] = -np.sign(x)
                albedo = _tint(0.6 + 0.08 * _noise(z * 3, y * 20, 5), (1, 0.98, 0.95))
            elif material == _FACADE:
                normal[0] = -np.sign(x)
                albedo, emit = self._facade(y, cols, walls[0], walls[1], light, walls[2], walls[3])
            elif material == _POLE:
                which = obj.ravel()[idx]
                for k, (xp, zp, r, _) in enumerate(poles):
                    on = which == k
                    normal[0, on], normal[2, on] = (x[on] - xp) / r, (z[on] - zp) / r
                lamp = (y > self.POLE_H - 0.35) & (np.float32([p[2] for p in poles])[which] == self.POLE_R)
                albedo = _tint(np.where(lamp, 0.75, 0.3 + 0.05 * _noise(y * 4, z, 7)), (1, 1, 1))
                if light.night:
                    emit = _tint(lamp * 1.0, (2.5, 2.2, 1.6))
            else:
                albedo, normal, emit, gloss = self._car(x, y, obj.ravel()[idx], face.ravel()[idx], cars, light)
            sunlit = 1 - self._shadowed(x, y, z, cars, sun)
            lit = np.clip(sun @ normal, 0, None) * (1 - light.shadow * (1 - sunlit))
            radiance = _tint(0.75 + 0.25 * normal[1], light.ambient) + _tint(lit, light.sun_rgb)
            if light.night:
                radiance += self._lamps(x, y, z, normal, self.LANE, cam_z)  # lamps on the car, not the camera
            colour = albedo * radiance
            if material == _CAR:
                colour += gloss * self._reflection(dx, dy, normal, sun, sunlit, light)
            _put(image, idx, colour if emit is None else colour + emit)
        image = np.ascontiguousarray(image.reshape(3, self.h, self.w).transpose(1, 2, 0))
        if light.night:                                             # glare around lamps and headlights
            image += 0.5 * cv2.GaussianBlur(np.clip(image - 0.9, 0, None), (0, 0), self.w / 60)
        return image

    @staticmethod
    def _sky(dx, dy, light):
        """A clear sky, horizon colour to zenith colour: nothing to match in it."""
        mix = np.clip(dy / np.sqrt(dx * dx + dy * dy + 1) * 2.5, 0, 1)
        return _tint(1 - mix, light.sky_horizon) + _tint(mix, light.sky_top)

    def _road(self, x, z, px, along):
        """Asphalt: grain, stains and patches at every scale (each fading out where it would alias), tyre tracks,
        a dashed centre and lane line, edge lines."""
        base = 0.3 + (_noise(x * 0.6, z * 0.3, 2) - 0.5) * 0.1
        for cell, amp, salt in ((0.1, 0.12, 1), (0.3, 0.08, 15), (1.2, 0.06, 16)):
            base = base + _fade(along * cell) * (_noise(x / cell, z / cell, salt) - 0.5) * amp
        tracks = 0.04 * np.exp(-((np.abs(_mod(x, 3.5) - self.LANE) - 0.75) / 0.3) ** 2)
        dashes = _cover((2.0 - np.abs(_mod(z, 10.0) - 2.0)) * along)
        lines = np.minimum(np.abs(x), np.abs(x + 3.5))               # the centre line, the left lanes' line
        edges = np.minimum(np.abs(x - self.KERBS[1] + 0.5), np.abs(x - self.KERBS[0] - 0.5))
        paint = np.maximum(_cover((0.06 - lines) * px) * dashes, _cover((0.06 - edges) * px))
        return _tint((base - tracks) * (1 - paint) + 0.8 * paint, (0.97, 0.98, 1.0))

    def _walk(self, x, z, px, along):
        """Worn concrete slabs laid in courses, each course shifted at random: joints that do not repeat exactly."""
        tile = 0.5
        course = np.floor(z / tile)
        x = x + tile * _hash(course, 0, 13)
        joint_x = np.abs(_mod(x, tile) - tile / 2)                  # distance to a joint is tile / 2 - this
        joint_z = np.abs(_mod(z, tile) - tile / 2)
        joints = np.maximum(_cover((joint_x - 0.23) * px), _cover((joint_z - 0.23) * along)) * _fade(along * tile)
        shade = 0.56 + 0.24 * (_hash(np.floor(x / tile), course, 3) - 0.5) + 0.1 * (_noise(x * 1.3, z * 1.3, 14) - 0.5)
        return _tint(shade * (1 - 0.35 * joints), (1.0, 0.96, 0.9))

    def _block(self, side, z):
        starts = self.blocks["starts"]
        return np.where(side == 1, np.searchsorted(starts[1], z, "right"), np.searchsorted(starts[0], z, "right")) - 1

    def _facade(self, y, cols, z_col, t_col, light, side, block):
        """Bricks or plaster with windows; a wall's z, depth and block are per column, so most terms are too."""
        rgb, tall, brick, cell, floor = (self.blocks[k][side, block] for k in ("rgb", "tall", "brick", "cell", "floor"))
        px_col = self.f / t_col
        along = px_col * px_col * np.abs(np.float32(self.WALLS)[side] - self.LANE) / self.f   # f * lateral / t^2
        shifts = np.float32([[0.0], [0.25]])                        # brick rows alternate by half a brick
        mortar_z = _cover((np.abs(_mod(z_col + shifts, 0.5) - 0.25) - 0.235) * along)   # (2, W)
        brick_z = np.floor((z_col + shifts) / 0.5)
        u = _mod(z_col, cell)
        sill = np.stack([np.minimum(u - 0.28 * cell, 0.78 * cell - u), np.minimum(u - 0.1 * cell, 0.9 * cell - u)])
        sill *= along                                               # (2, W): upper floors, ground floor
        rgb, tall, brick, cell, floor = rgb.T[:, cols], tall[cols], brick[cols], cell[cols], floor[cols]
        px, z = self.fy / t_col[cols], z_col[cols]                  # px per metre up the wall
        row = np.floor(y / 0.25)
        odd = (row - 2 * np.floor(row / 2)).astype(np.intp)
        mortar = np.maximum(_cover((np.abs(_mod(y, 0.25) - 0.125) - 0.11) * px), mortar_z[odd, cols])
        mortar *= _fade(px * 0.25)
        bricks = 0.82 + 0.3 * _hash(brick_z[odd, cols], row, 4)
        plaster = 0.92 + 0.08 * (_noise(z * 1.5, y * 1.5, 6) - 0.5)   # faint
        tone = np.where(brick, bricks * (1 - mortar) + 1.25 * mortar, plaster)
        tone = np.where(y > tall - 0.35, 1.2, np.where(y < 0.6, 0.7, tone))      # cornice, plinth
        level, v = np.floor(y / floor), _mod(y, floor)
        ground = level < 1
        v0, v1 = np.where(ground, 0.5, 0.85), np.where(ground, 2.5, 2.3)
        inset = np.minimum(sill[ground.astype(np.intp), cols], np.minimum(v - v0, v1 - v) * px)
        window = _cover(inset) * (y < tall - 0.7)
        glass = _cover(inset - 0.08 * px) * window
        albedo = tone * (1 - window) * rgb + window * 0.8
        glass_rgb = _tint(np.ones_like(v), (0.08, 0.1, 0.13)) + _tint(np.clip((v - v0) / 1.6, 0, 1) * 0.35,
                                                                      light.sky_horizon)
        albedo = albedo * (1 - glass) + glass * glass_rgb
        if not light.night:
            return albedo, None
        on = _hash(np.floor(z / cell), level + 100 * side[cols], 9) < 0.3
        return albedo, _tint(glass * on, (0.75, 0.6, 0.35))

    @classmethod
    def _reflection(cls, dx, dy, normal, sun, sunlit, light):
        """(3, n) light a mirror-like coat reflects towards a camera looking along (dx, dy, 1): the sky or the
        ground behind the camera, Fresnel-weighted, and the sun's highlight. It depends on where the camera is, so
        the two views see it differently (no disparity fits it)."""
        view = np.stack([dx, dy, np.ones_like(dx)])
        view /= np.linalg.norm(view, axis=0)
        cos = np.clip(-(view * normal).sum(0), 0, 1)
        mirror = view + 2 * cos * normal                             # the reflected ray, unit length
        fresnel = 0.1 + 0.9 * (1 - cos) ** 5
        up = mirror[1] > 0
        env = np.where(up, cls._sky(mirror[0] / np.maximum(mirror[2], 0.1), mirror[1], light),
                       _tint(np.ones_like(cos), light.ambient) * 0.3)
        highlight = np.clip(sun @ mirror, 0, 1) ** 300 * 8 * sunlit
        return fresnel * env + _tint(highlight, light.sun_rgb)

    def _car(self, x, y, which, face, cars, light):
        """A box: dark tyre band, glass band, number plate and lamps on the face towards the camera; gloss, (n,):
        how mirror-like each pixel is (glass, paint, the rest)."""
        albedo, normal, emit = (np.zeros((3, x.size), np.float32) for _ in range(3))
        gloss = np.zeros(x.size, np.float32)
        for k, (lo, hi, car) in enumerate(cars):
            on = np.flatnonzero(which == k)
            if on.size == 0:
                continue
            fk, yy = face[on], y[on]
            sign = np.where(fk == 0, np.where(x[on] < (lo[0] + hi[0]) / 2, -1, 1), np.where(fk == 1, 1, -1))
            normal[fk, on] = sign                                   # entered through a side, the roof, or the back
            across = np.where(fk == 0, 0.0, x[on] - lo[0])
            extent = hi[0] - lo[0]
            inset = (fk == 0) | ((across > 0.2) & (across < extent - 0.2))
            glass = (yy > 0.85) & (yy < hi[1] - 0.08) & (fk != 1) & inset
            body = _tint(np.where(yy < 0.3, 0.05, 1.0), car["rgb"])
            body = np.where(glass, _tint(0.15 * (yy - 0.85), (1, 1, 1)) + np.float32([[0.05], [0.06], [0.08]]), body)
            lamp = (fk == 2) & (yy > 0.6) & (yy < 0.8) & ((across < 0.35) | (across > extent - 0.35))
            plate = (fk == 2) & (yy > 0.35) & (yy < 0.5) & (np.abs(across - extent / 2) < 0.25)
            colour = np.float32([0.8, 0.05, 0.05]) if car["rear"] else np.float32([0.95, 0.95, 0.85])
            body[:, plate] = 0.85
            body[:, lamp] = colour[:, None]
            albedo[:, on] = body
            gloss[on] = np.where(glass, 0.9, np.where((yy < 0.3) | plate | lamp, 0.1, 0.5))
            if light.night:
                emit[:, on[lamp]] = colour[:, None] * (1.5 if car["rear"] else 4.0)
        return albedo, normal, emit, gloss

    def _shadowed(self, x, y, z, cars, sun):
        """1 where the sun is hidden by the wall on its side (walls of stepped height) or, on the ground, by a car."""
        if sun[1] >= 0.999:
            return np.zeros_like(x)
        s = 0 if sun[0] < 0 else 1
        u = np.maximum((self.WALLS[s] - x) / sun[0], 0)
        tall = self.blocks["tall"][s, np.searchsorted(self.blocks["starts"][s], z + u * sun[2], "right") - 1]
        shade = (y + u * sun[1] < tall).astype(np.float32)
        low = y < 0.2
        reach = 0.7 / max(sun[1], 0.15)                             # a car's shadow: its footprint moved from the sun
        px, pz = x + reach * sun[0], z + reach * sun[2]
        for lo, hi, _ in cars:
            shade[low & (px > lo[0]) & (px < hi[0]) & (pz > lo[2]) & (pz < hi[2])] = 1
        return shade

    def _lamps(self, x, y, z, normal, car_x, cam_z):
        """Night light: the ego car's low beams and the street lamps, Lambertian with distance falloff."""
        vx, vy, vz = x - car_x, y - 0.7, z - cam_z
        dist = np.sqrt(vx * vx + vy * vy + vz * vz) + 1e-3
        cone = np.clip((vz / dist - 0.9) / 0.07, 0, 1) * (vy < 0.05 * vz)
        facing = 0.3 + 0.7 * np.clip(-(normal[0] * vx + normal[1] * vy + normal[2] * vz) / dist, 0, 1)  # wrapped
        light = _tint(6.0 * cone * facing / (1 + (dist / 8) ** 2), (1.0, 0.95, 0.85))
        lamps = np.zeros_like(x)
        gap = self.POLES[0][4]
        for xp, z0 in zip(self.POLES[0][:2], self.pole_z0[0]):
            zp = z0 + gap * np.round((z - z0) / gap)
            lx, ly, lz = xp - np.sign(xp) * 0.8 - x, self.POLE_H - y, zp - z
            d2 = lx * lx + ly * ly + lz * lz + 1e-3
            lamps += 8.0 * np.clip((normal[0] * lx + normal[1] * ly + normal[2] * lz) / np.sqrt(d2), 0, 1) / (4 + d2)
        return light + _tint(lamps, (1.0, 0.8, 0.55))


def _tint(grey, rgb):
    """(3, n) colour from an (n,) intensity."""
    return np.float32(rgb)[:, None] * np.asarray(grey, np.float32)[None, :]


def _put(image, idx, colour):
    for c in range(3):
        image[c][idx] = colour[c]


def _mod(a, period):
    return a - np.floor(a / period) * period


def _hash(ix, iy, salt):
    """A deterministic pseudo-random value in [0, 1] per integer lattice point."""
    h = (np.asarray(ix).astype(np.int64) * 73856093) ^ (np.asarray(iy).astype(np.int64) * 19349663) ^ (salt * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float32) / np.float32(65535)


def _noise(u, v, salt):
    """Smooth value noise, one lattice cell per unit."""
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = u - iu, v - iv
    fu, fv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    a, b, c, d = _hash(iu, iv, salt), _hash(iu + 1, iv, salt), _hash(iu, iv + 1, salt), _hash(iu + 1, iv + 1, salt)
    return (a + (b - a) * fu + (c - a) * fv + (a - b - c + d) * fu * fv).astype(np.float32)


def _cover(signed_px):
    """Antialiased coverage of a pixel at a signed distance (px, positive inside) from an edge."""
    return np.clip(0.5 + signed_px, 0, 1).astype(np.float32)


def _fade(period_px):
    """Contrast of a pattern whose period is period_px on screen: none below 2 px, where it would alias."""
    return np.clip((period_px - 2) / 3, 0, 1).astype(np.float32)
