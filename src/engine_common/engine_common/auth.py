"""Command authority: the plant applies only commands signed with the run's key.

rclpy Jazzy's MessageInfo names no publisher, so a `source` string is all a subscriber can see of
who sent a command, and anyone can write one. Instead, `engine-mpc run` / `engine-mpc launch`
generate a key per run and hand it, outside DDS, to the command supervisor and the plant only (in
the environment variable KEY_ENV of those two processes); the supervisor signs every command it
forwards, the plant verifies. The tag is an HMAC-SHA256 over the cycle, the three values (their
IEEE-754 bits) and the source, so a tag can be neither forged nor moved to another cycle or value.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import struct

KEY_ENV = "ENGINE_MPC_COMMAND_KEY"
TAG_HEX = 32          # 128 bits of the HMAC, as hex


class BadKey(ValueError):
    """A key that is there but unusable (too short, not hex)."""


def new_key() -> str:
    return secrets.token_hex(32)


def key_from_env(env=None) -> bytes | None:
    """The run's key from the environment; None when unset or empty (authentication off)."""
    text = (os.environ if env is None else env).get(KEY_ENV, "").strip()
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
