"""Command authority: the plant applies only commands signed with the run's key.

rclpy Jazzy's MessageInfo names no publisher, so a `source` string is all a subscriber can see of
who sent a command, and anyone can write one. Instead, `engine-mpc run` / `engine-mpc launch`
generate a key per run and hand it, outside DDS, to the command supervisor and the plant only;
the supervisor signs every command it forwards, the plant verifies.

The key travels in an inherited pipe (`hand_over`; KEY_FD_ENV names its descriptor), which the
node reads once and closes. A process's environment is readable by every other process of the
same user (/proc/<pid>/environ); a pipe that was read and closed is readable by nobody. Under
`ros2 launch`, which cannot pass a descriptor, the key comes in KEY_ENV itself.

The tag is an HMAC-SHA256 over the cycle, the three values (their IEEE-754 bits) and the source,
so a tag can be neither forged nor moved to another cycle or value.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import struct

KEY_ENV = "ENGINE_MPC_COMMAND_KEY"
KEY_FD_ENV = "ENGINE_MPC_COMMAND_KEY_FD"
TAG_HEX = 32          # 128 bits of the HMAC, as hex


class BadKey(ValueError):
    """A key that is there but unusable (too short, not hex)."""


def new_key() -> str:
    return secrets.token_hex(32)


def hand_over(env: dict) -> int | None:
    """Move the key out of a child's `env` (changed in place) into a pipe: returns the pipe's
    read end, to pass to the child (subprocess `pass_fds`) and close here once it started, or
    None when `env` holds no key. KEY_FD_ENV tells the child which descriptor to read."""
    key = env.pop(KEY_ENV, None)
    if not key:
        return None
    r, w = os.pipe()
    try:
        os.write(w, key.encode())    # 64 hex digits: far below a pipe's buffer, never blocks
    finally:
        os.close(w)
    env[KEY_FD_ENV] = str(r)
    return r


_handed: dict[int, str] = {}    # descriptor -> what was read from it (it is read only once)


def _read_handed(fd_text: str) -> str:
    try:
        fd = int(fd_text)
    except ValueError:
        raise BadKey(f"{KEY_FD_ENV} must name a file descriptor, not '{fd_text}'") from None
    if fd not in _handed:
        chunks = []
        try:
            while chunk := os.read(fd, 4096):
                chunks.append(chunk)
            os.close(fd)
        except OSError as exc:
            raise BadKey(f"cannot read the command key from descriptor {fd} ({KEY_FD_ENV}): "
                         f"{exc.strerror}") from None
        _handed[fd] = b"".join(chunks).decode(errors="replace")
    return _handed[fd]


def key_from_env(env=None) -> bytes | None:
    """The run's key: read from the descriptor KEY_FD_ENV names (once per process; it is then
    closed), else from KEY_ENV; None when neither is set (authentication off)."""
    env = os.environ if env is None else env
    fd_text = env.get(KEY_FD_ENV, "").strip()
    text = (_read_handed(fd_text) if fd_text else env.get(KEY_ENV, "")).strip()
    if not text:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise BadKey(f"{KEY_ENV} must be hex digits") from None
    if len(key) < 16:
        raise BadKey(f"{KEY_ENV} must hold at least 16 bytes (32 hex digits)")
    return key


def _payload(cycle: int, fq: float, soi: float, vgt: float, source: str) -> bytes:
    return struct.pack("<Iddd", int(cycle), float(fq), float(soi), float(vgt)) + source.encode()


def tag(key: bytes, cycle: int, fq: float, soi: float, vgt: float, source: str) -> str:
    mac = hmac.new(key, _payload(cycle, fq, soi, vgt, source), hashlib.sha256)
    return mac.hexdigest()[:TAG_HEX]


def verify(key: bytes, cycle: int, fq: float, soi: float, vgt: float, source: str,
           given: str) -> bool:
    return hmac.compare_digest(tag(key, cycle, fq, soi, vgt, source), given or "")


def sign(key: bytes, msg) -> None:
    """Set `msg.auth_tag` of an ActuatorCommand in place."""
    msg.auth_tag = tag(key, msg.cycle, msg.fq_mg, msg.soi_cad_atdc, msg.vgt_pct, msg.source)


def verified(key: bytes, msg) -> bool:
    return verify(key, msg.cycle, msg.fq_mg, msg.soi_cad_atdc, msg.vgt_pct, msg.source,
                  msg.auth_tag)
