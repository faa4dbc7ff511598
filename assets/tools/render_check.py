"""Render agentview / eye_in_hand PNGs of a layout (visual sanity check). Needs MUJOCO_GL=egl.

Run: MUJOCO_GL=egl /work/venvs/mj/bin/python assets/tools/render_check.py TASK OUT_PREFIX
"""
import struct
import sys
import zlib

import mujoco

import layouts_check


def png(a, fn):
    h, w, _ = a.shape
    raw = b"".join(b"\x00" + a[i].tobytes() for i in range(h))

    def chunk(t, x):
        return struct.pack(">I", len(x)) + t + x + struct.pack(">I", zlib.crc32(t + x) & 0xFFFFFFFF)

    with open(fn, "wb") as fh:
        fh.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                 + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def main():
    task, out = int(sys.argv[1]), sys.argv[2]
    m, d = layouts_check.build(task)
    for _ in range(250):
        mujoco.mj_step(m, d)
    r = mujoco.Renderer(m, 256, 256)
    for cam in ("agentview", "eye_in_hand"):
        r.update_scene(d, cam)
        png(r.render(), f"{out}_{cam}.png")


if __name__ == "__main__":
    main()
