"""Reads rigid bodies from a motion-capture server with libmotioncapture's Python
bindings (`motioncapture`), as Crazyswarm2's tracking node does, and prints them as JSON:
{"frames": N, "bodies": {name: {"p": [x, y, z], "q": [x, y, z, w]}}} from the last frame
in which every expected body was seen.

usage: read.py TYPE HOSTNAME FRAMES NAME [NAME ...]
"""
import json
import sys
import time

import motioncapture


def main():
    kind, hostname, frames, names = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
    mc = motioncapture.connect(kind, {"hostname": hostname})
    seen = {}
    got = 0
    deadline = time.time() + 20.0
    while got < frames and time.time() < deadline:
        mc.waitForNextFrame()
        bodies = mc.rigidBodies
        frame = {}
        for name, body in bodies.items():
            p = body.position
            q = body.rotation
            frame[name] = {"p": [float(p[0]), float(p[1]), float(p[2])],
                           "q": [q.x, q.y, q.z, q.w]}
        if all(n in frame for n in names):
            seen = frame
            got += 1
    print(json.dumps({"frames": got, "bodies": seen}))
    sys.exit(0 if got >= frames else 1)


if __name__ == "__main__":
    main()
