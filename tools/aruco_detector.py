#!/usr/bin/env python3
"""Reference marker detector for Perimeter's camera bridge.

Grabs frames from an overhead camera, finds ArUco markers with OpenCV and sends one detection
datagram per frame (pixel form, with the four corners) to `camera_bridge run --listen ADDR
--calibration CAL.toml`. The capture stamp is CLOCK_MONOTONIC right after the frame is grabbed,
on this host, so the bridge keeps it as the capture time. Every datagram carries this run's
session, a random number drawn at start, so that the bridge recognises a restart (frames from 1
again) instead of dropping them as stale. With --key-file each datagram ends in an HMAC-SHA256
tag under that key, for `camera_bridge run --key-file` with the same file.

    pip install opencv-contrib-python      # OpenCV >= 4.7 with the aruco module
    python3 tools/aruco_detector.py --camera 0 --dest 127.0.0.1:5600 [--dict DICT_4X4_50]
        [--width 1280 --height 720] [--format json|compact] [--key-file KEY] [--show]

Mount each robot's marker with its top edge towards the robot's front: ArUco returns the
corners clockwise from the marker's top-left, so the first two span the top edge, which the
bridge takes as the forward edge. `--self-test` prints the datagrams for a fixed detection
(no camera and no OpenCV needed), for checking the encoders against the bridge.
"""

import argparse
import hashlib
import hmac
import json
import secrets
import socket
import struct
import sys
import time

COMPACT_MAGIC = b"PMD1"
KIND_PIXEL_CORNERS = 2
FLAG_CAPTURE_NS = 1
FLAG_SESSION = 2
TAG_MAGIC = b"PMAC"
MIN_KEY_LEN = 16


def now_ns():
    """CLOCK_MONOTONIC in ns: the clock the bridge and the whole pipeline stamp with."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def encode_json(session, frame, capture_ns, markers):
    """markers: [(id, [[u, v] x 4])] in ArUco corner order."""
    return json.dumps(
        {
            "frame": frame,
            "session": session,
            "capture_ns": capture_ns,
            "pixels": [
                {"id": int(i), "corners": [[float(u), float(v)] for u, v in c]}
                for i, c in markers
            ],
        },
        separators=(",", ":"),
    ).encode()


def encode_compact(session, frame, capture_ns, markers):
    """The compact binary datagram (docs/camera.md, "Compact binary datagrams"), kind 2."""
    out = bytearray(COMPACT_MAGIC)
    flags = FLAG_CAPTURE_NS | FLAG_SESSION
    out += struct.pack("<BBHQQQ", KIND_PIXEL_CORNERS, flags, len(markers), frame, capture_ns, session)
    for i, c in markers:
        out += struct.pack("<I8ff", int(i), *[float(x) for uv in c for x in uv], 1.0)
    return bytes(out)


def sign(key, body):
    """body + "PMAC" + HMAC-SHA256(key, body) (docs/camera.md, "Authentication")."""
    return body + TAG_MAGIC + hmac.new(key, body, hashlib.sha256).digest()


def load_key(path):
    """The key file's bytes less surrounding whitespace, as the bridge reads it."""
    try:
        with open(path, "rb") as f:
            key = f.read().strip()
    except OSError as e:
        sys.exit(f"--key-file {path}: {e.strerror}")
    if len(key) < MIN_KEY_LEN:
        sys.exit(f"--key-file {path}: {len(key)} bytes, expected at least {MIN_KEY_LEN} "
                 "(e.g. `openssl rand -hex 32 > FILE`)")
    return key


def self_test(key):
    markers = [(17, [[340, 230], [340, 250], [320, 250], [320, 230]]),
               (18, [[100.5, 80], [120, 80], [120, 99.25], [100.5, 99.25]])]
    for encode in (encode_json, encode_compact):
        body = encode(7, 42, 123456789, markers)
        print((sign(key, body) if key else body).hex())


def parse_dest(text):
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        sys.exit(f"--dest {text!r}: expected HOST:PORT")
    return host, int(port)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--camera", default="0", help="camera index or video device/URL (default 0)")
    p.add_argument("--dest", default="127.0.0.1:5600", help="camera_bridge address HOST:PORT")
    p.add_argument("--dict", default="DICT_4X4_50", help="ArUco dictionary (default DICT_4X4_50)")
    p.add_argument("--width", type=int, help="capture width (px)")
    p.add_argument("--height", type=int, help="capture height (px)")
    p.add_argument("--format", choices=["json", "compact"], default="json", help="datagram format")
    p.add_argument("--key-file", help="sign every datagram with this shared key file (as camera_bridge run --key-file)")
    p.add_argument("--show", action="store_true", help="show the image with the detections")
    p.add_argument("--self-test", action="store_true", help="print the datagrams of a fixed detection")
    args = p.parse_args()
    key = load_key(args.key_file) if args.key_file else None
    if args.self_test:
        self_test(key)
        return

    try:
        import cv2
    except ImportError:
        sys.exit("OpenCV is missing: pip install opencv-contrib-python")
    if not hasattr(cv2.aruco, args.dict):
        sys.exit(f"--dict {args.dict!r}: not an OpenCV ArUco dictionary")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, args.dict))
    detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    source = int(args.camera) if args.camera.isdigit() else args.camera
    cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        sys.exit(f"cannot open camera {args.camera!r}")
    if args.width and args.height:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, args.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, args.height)
    dest = parse_dest(args.dest)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    encode = encode_compact if args.format == "compact" else encode_json
    # A new number every run: a restart is a new session to the bridge. 53 bits: exact in any
    # JSON reader, doubles included; two runs drawing the same are one in 9e15.
    session = secrets.randbits(53)
    frame = 0
    print(f"sending {args.format} detections to {args.dest}; Ctrl-C stops", file=sys.stderr)
    try:
        while True:
            if not cap.grab():
                sys.exit("the camera stopped delivering frames")
            capture = now_ns()  # the earliest point after the exposure this API offers
            ok, image = cap.retrieve()
            if not ok:
                continue
            frame += 1
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            corners, ids, _ = detector.detectMarkers(gray)
            markers = [] if ids is None else [(int(i), c.reshape(4, 2).tolist()) for i, c in zip(ids.flatten(), corners)]
            body = encode(session, frame, capture, markers)
            sock.sendto(sign(key, body) if key else body, dest)
            if args.show:
                cv2.aruco.drawDetectedMarkers(image, corners, ids)
                cv2.imshow("perimeter detector", image)
                if cv2.waitKey(1) == 27:
                    break
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
