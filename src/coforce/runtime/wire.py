"""What travels between the plant and the controllers: key layout, message codec, Zenoh set-up.

Key layout (star topology: each controller talks to the plant only, on its own keys)::

    coforce/<run>/robot<i>/measurement    plant → controller i: Measurement (t, q, q̇, f) of step k
    coforce/<run>/robot<i>/command        controller i → plant: Command (τ) of step k, plus its
                                          diagnostics (info), and HELLO / BYE

``<run>`` is the run identifier (32 hex digits). The layout follows ROS 2's habit of one topic
per robot namespace (``/robot<i>/...``) so that a bridge can map it one to one.

Message (little-endian): magic ``CFRC``, version (u8), kind (u8), run id (16 bytes), robot (u16),
step k (u64), time t (f64), then named float64 arrays: count (u8), and per array its name
(u8 length + UTF-8), ndim (u8), shape (u32 each) and data. float64 travels bit for bit, so a
lock-step run reproduces the in-process one exactly. A message whose run id or robot index is
not the receiver's is ignored and counted (never acted on).

Zenoh: peer mode, multicast and gossip scouting off, explicit endpoints only. A node binds to
127.0.0.1 unless the user passes another endpoint; controllers listen on nothing.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from coforce.errors import CoforceError

__all__ = [
    "MEAS",
    "CMD",
    "HELLO",
    "BYE",
    "STOP",
    "Message",
    "encode",
    "decode",
    "measurement_key",
    "command_key",
    "zenoh_config",
    "read_secret",
    "SECRET_ENV",
    "CONTROLLER_USER",
    "check_endpoint",
    "WireError",
]

MAGIC = b"CFRC"
VERSION = 1
MEAS, CMD, HELLO, BYE, STOP = 1, 2, 3, 4, 5
_HEAD = struct.Struct("<4sBB16sHQd")


class WireError(CoforceError, ValueError):
    """A message that cannot be decoded (not ours, truncated, wrong version)."""


@dataclass
class Message:
    kind: int
    run_id: bytes  # 16 bytes
    robot: int
    k: int
    t: float
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    text: str = ""  # JSON side data (HELLO: scenario hash; BYE: the controller's statistics)


_U8 = struct.Struct("<B")
_F64 = np.dtype("<f8")
_DIMS = [struct.Struct(f"<{nd}I") for nd in range(256)]  # the shape of an nd-array


def encode(m: Message) -> bytes:
    parts = [_HEAD.pack(MAGIC, VERSION, m.kind, m.run_id, m.robot, m.k, m.t)]
    arrays = m.arrays
    if m.text:
        arrays = dict(arrays)
        arrays["__text__"] = np.frombuffer(m.text.encode(), dtype=np.uint8).astype(np.float64)
    parts.append(_U8.pack(len(arrays)))
    for name, a in arrays.items():
        a = np.asarray(a, dtype=_F64, order="C")  # (ascontiguousarray would make a 0-d array 1-d)
        nb = name.encode()
        parts.append(_U8.pack(len(nb)))
        parts.append(nb)
        parts.append(_U8.pack(a.ndim))
        parts.append(_DIMS[a.ndim].pack(*a.shape))
        parts.append(a.tobytes())
    return b"".join(parts)


#: layouts of messages decoded before, by (kind, length): each array's descriptor bytes (name,
#: ndim, shape) and where its data lies. A message of the same kind and length whose
#: descriptors are those bytes has its arrays at those places: the run's messages are read
#: without being parsed again (a command in 9 µs instead of 22 µs)
_LAYOUTS: dict[tuple[int, int], tuple] = {}


def decode(b: bytes) -> Message:
    if len(b) < _HEAD.size + 1:
        raise WireError("message too short")
    magic, ver, kind, run_id, robot, k, t = _HEAD.unpack_from(b, 0)
    if magic != MAGIC or ver != VERSION:
        raise WireError("not a coforce message (magic or version)")
    lay = _LAYOUTS.get((kind, len(b)))
    if lay is not None:
        descs, spec = lay
        for start, end, d in descs:
            if b[start:end] != d:
                break
        else:
            arrays = {}
            for name, o, e, shape in spec:
                a = np.frombuffer(bytearray(b[o:e]), dtype=_F64)  # its own, aligned, writable
                arrays[name] = a if shape is None else a.reshape(shape)
            return Message(kind, run_id, robot, k, t, arrays, "")
    return _parse(b, kind, run_id, robot, k, t)


def _parse(b: bytes, kind, run_id, robot, k, t) -> Message:
    """The full decoding (the reference); remembers the layout of a message without text."""
    off = _HEAD.size
    n = b[off]
    off += 1
    arrays, text = {}, ""
    descs, spec = [(off - 1, off, b[off - 1 : off])], []
    try:
        for _ in range(n):
            start = off
            ln = b[off]
            off += 1
            name = b[off : off + ln].decode()
            off += ln
            nd = b[off]
            off += 1
            shape = _DIMS[nd].unpack_from(b, off)
            off += 4 * nd
            size = math.prod(shape)
            a = np.frombuffer(b, dtype=_F64, count=size, offset=off).copy()
            if nd != 1:
                a = a.reshape(shape)
            descs.append((start, off, b[start:off]))
            spec.append((name, off, off + 8 * size, None if nd == 1 else tuple(shape)))
            off += 8 * size
            if name == "__text__":
                text = a.astype(np.uint8).tobytes().decode()
            else:
                arrays[name] = a
    except (struct.error, ValueError, IndexError, UnicodeDecodeError) as exc:
        raise WireError(f"malformed message: {exc}") from None
    if not text and off == len(b) and len(_LAYOUTS) < 256:
        _LAYOUTS[(kind, len(b))] = (tuple(descs), tuple(spec))
    return Message(kind, run_id, robot, k, t, arrays, text)


def measurement_key(run: str, robot: int) -> str:
    return f"coforce/{run}/robot{robot}/measurement"


def command_key(run: str, robot: int) -> str:
    return f"coforce/{run}/robot{robot}/command"


def check_endpoint(endpoint: str, *, what: str) -> str:
    """``tcp/HOST:PORT`` with a numeric port; anything else is a one-line error."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.rpartition(":")
    if proto not in ("tcp", "udp") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise WireError(
            f"{what}: {endpoint!r} is not an endpoint; write tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447"
        )
    return endpoint


#: the environment variable that hands a node its run's secret (not in its command line, which
#: ``ps`` shows to every user); ``--secret-file`` names a file holding it instead
SECRET_ENV = "COFORCE_RUNTIME_SECRET"
#: the user name the controllers authenticate with (Zenoh's user/password authentication)
CONTROLLER_USER = "coforce-controller"


def read_secret(secret_file: str | None = None) -> str | None:
    """The run's secret: the first line of ``secret_file``, else ``$COFORCE_RUNTIME_SECRET``,
    else None (no authentication: a node started by hand without one)."""
    import os

    if secret_file is not None:
        try:
            with open(secret_file, encoding="utf-8") as f:
                secret = f.readline().strip()
        except OSError as exc:
            raise CoforceError(
                f"--secret-file {secret_file}: cannot read it: {exc.strerror}"
            ) from None
        if not secret:
            raise CoforceError(f"--secret-file {secret_file}: its first line is empty")
        return secret
    return os.environ.get(SECRET_ENV) or None


def zenoh_config(
    *,
    listen: list[str],
    connect: list[str],
    secret: str | None = None,
    dictionary_file: str | None = None,
):
    """A Zenoh config: peer mode, explicit endpoints, no scouting, low-latency transport.

    With ``secret``, Zenoh's user/password authentication: a connecting node (a controller)
    presents ``CONTROLLER_USER`` and the secret; a listening node (the plant) gives
    ``dictionary_file`` (``user:password`` lines) and accepts only the peers it lists, so a
    peer without the run's secret is never connected and none of its messages arrive."""
    import zenoh

    c = zenoh.Config()
    if secret is not None:
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(CONTROLLER_USER))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(secret))
    if dictionary_file is not None:
        c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(dictionary_file))
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5(
        "transport/unicast/lowlatency", "true"
    )  # measured: 360 µs round trip against 425 µs with the default
    c.insert_json5("transport/unicast/qos/enabled", "false")  # required by lowlatency
    return c
