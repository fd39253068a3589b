"""The constants of the project's portable math (csrc/pmath.h): tables and polynomial
coefficients, computed from their definitions in 80-digit decimal arithmetic and rounded once to
binary64 (Python's Decimal -> float conversion rounds correctly).

`python -m engine_common.pmath_gen` writes csrc/pmath_tables.h; tests/unit/test_pmath.py holds the
committed file equal to what this prints, so no constant is typed by hand.
"""
from __future__ import annotations

import struct
import sys
from decimal import Decimal, getcontext
from fractions import Fraction
from math import factorial
from pathlib import Path

getcontext().prec = 80
HEADER = Path(__file__).parent / "csrc" / "pmath_tables.h"

EXP_N = 128                      # 2^(j/N) table entries
LOG_N = 128                      # log table entries
LOG_OFF_BITS = 0x3FE6000000000000  # the reduced log argument lies in [0.6875, 1.375)


def bits_of(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def from_bits(b: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", b))[0]


def round_bits(x: Fraction, bits: int) -> float:
    """x rounded to nearest with `bits` significant bits (ties to even), exactly a double."""
    if x == 0:
        return 0.0
    sign = -1 if x < 0 else 1
    x = abs(x)
    e = 0
    while x >= 2:
        x /= 2
        e += 1
    while x < 1:
        x *= 2
        e -= 1
    m = round(x * 2 ** (bits - 1))            # round() on a Fraction: ties to even
    return sign * float(Fraction(m, 2 ** (bits - 1)) * Fraction(2) ** e)


def dd(v: Decimal) -> tuple[float, float]:
    """v as a double-double: hi = v rounded, lo = (v - hi) rounded."""
    hi = float(v)
    return hi, float(v - Decimal(hi))


def ln(v) -> Decimal:
    return Decimal(v).ln()


def constants() -> dict[str, float]:
    ln2 = ln(2)
    c: dict[str, float] = {}
    c["PM_INV_LN2_N"] = float(EXP_N / ln2)
    # k * LN2_HI_N exact for |k| < 2^18 (the whole exp range): 35 significant bits
    hi = round_bits(Fraction(ln2 / EXP_N), 35)
    c["PM_LN2_HI_N"] = hi
    c["PM_LN2_LO_N"] = float(ln2 / EXP_N - Decimal(hi))
    # k * LN2_HI exact for |k| < 2^11 (every binary exponent): 42 bits
    hi = round_bits(Fraction(ln2), 42)
    c["PM_LN2_HI"] = hi
    c["PM_LN2_LO"] = float(ln2 - Decimal(hi))
    # pi/2 in three parts, k * the first two exact for |k| < 2^20
    pi = _pi()
    p1 = round_bits(Fraction(pi / 2), 33)
    p2 = round_bits(Fraction(pi / 2 - Decimal(p1)), 33)
    p3 = float(pi / 2 - Decimal(p1) - Decimal(p2))
    c["PM_PIO2_1"], c["PM_PIO2_2"], c["PM_PIO2_3"] = p1, p2, p3
    c["PM_2_OVER_PI"] = float(2 / pi)
    return c


def _pi() -> Decimal:
    """pi to the context's precision (Machin's formula)."""
    def arctan_inv(n: int) -> Decimal:
        x = Decimal(1) / n
        x2, term, s, k = x * x, x, x, 1
        while True:
            term *= -x2
            k += 2
            d = term / k
            if abs(d) < Decimal(10) ** (-getcontext().prec - 2):
                return s
            s += d
    return 4 * (4 * arctan_inv(5) - arctan_inv(239))


def exp_table() -> list[tuple[float, float]]:
    """2^(j/N) as double-doubles, j = 0..N-1."""
    ln2 = ln(2)
    return [dd((ln2 * j / EXP_N).exp()) for j in range(EXP_N)]


def log_table() -> list[tuple[float, float, float]]:
    """(invc, -log(invc) hi, lo) for each of the N sub-intervals of [0.6875, 1.375) that the
    top 7 bits of (bits(x) - LOG_OFF_BITS) select: invc is 1/(the interval's midpoint) rounded
    to 26 significant bits, so that z * invc is exact as a double-double (Dekker's product);
    hi is a multiple of 2^-42, as k * LN2_HI is, so that their sum is exact (lo holds the rest)."""
    out = []
    grid = Decimal(2) ** -42
    for i in range(LOG_N):
        lo = Fraction(from_bits(LOG_OFF_BITS + (i << 45)))
        hi = Fraction(from_bits(LOG_OFF_BITS + ((i + 1) << 45)))
        invc = round_bits(1 / ((lo + hi) / 2), 26)
        v = -ln(Decimal(invc))
        h = float((v / grid).to_integral_value() * grid)
        out.append((invc, h, float(v - Decimal(h))))
    return out


def reciprocal(n: int) -> float:
    return float(Fraction(1, n))


def bernoulli(n: int) -> Fraction:
    """B_n (B_1 = +1/2), the Akiyama-Tanigawa algorithm in exact rationals."""
    a = [Fraction(0)] * (n + 1)
    for m in range(n + 1):
        a[m] = Fraction(1, m + 1)
        for j in range(m, 0, -1):
            a[j - 1] = j * (a[j - 1] - a[j])
    return a[0]


def tanh_coefficient(n: int) -> Fraction:
    """The coefficient of x^(2n-1) in tanh x: 2^2n (2^2n - 1) B_2n / (2n)!."""
    return Fraction(2 ** (2 * n) * (2 ** (2 * n) - 1)) * bernoulli(2 * n) / factorial(2 * n)


def series() -> dict[str, list[float]]:
    """Taylor coefficients, each an exact rational (1/n, 1/n!, tanh's) correctly rounded."""
    return {
        # e^r - 1 - r = r^2 (1/2 + r/6 + r^2/24 + r^3/120): |r| <= ln2/256
        "PM_EXP_C": [reciprocal(factorial(n)) for n in range(2, 6)],
        # expm1(x) = x + x^2/2 + x^3 (1/6 + x/24 + ... + x^9/12!): |x| < 1/8
        "PM_EXPM1_C": [reciprocal(factorial(n)) for n in range(3, 13)],
        # tanh(x) = x + x^3 (-1/3 + 2 x^2/15 - ...): |x| < 1/16, up to x^17
        "PM_TANH_C": [float(tanh_coefficient(n)) for n in range(2, 10)],
        # log1p(r) - r + r^2/2 = r^3/3 - r^4/4 + ...: |r| < 2^-8 (table path), 1/32 (near 1)
        "PM_LOG_T": [(-1) ** (n + 1) * reciprocal(n) for n in range(3, 10)],
        "PM_LOG_1": [(-1) ** (n + 1) * reciprocal(n) for n in range(3, 15)],
        # sin r = r + r^3 S(r^2), cos r = 1 - r^2/2 + r^4 C(r^2): |r| <= pi/4
        "PM_SIN_C": [(-1) ** k * reciprocal(factorial(2 * k + 1)) for k in range(1, 10)],
        "PM_COS_C": [(-1) ** k * reciprocal(factorial(2 * k)) for k in range(2, 11)],
    }


def _lit(x: float) -> str:
    return x.hex() if x != 0 else "0x0p+0"


def render() -> str:
    lines = ["/* Generated by `python -m engine_common.pmath_gen`: do not edit. Every constant is",
             " * its definition evaluated in 80-digit decimal arithmetic, rounded once to binary64",
             " * (hexadecimal literals: exact). */",
             "#ifndef ENGINE_MPC_PMATH_TABLES_H", "#define ENGINE_MPC_PMATH_TABLES_H", ""]
    for k, v in constants().items():
        lines.append(f"#define {k} {_lit(v)}")
    lines.append(f"#define PM_EXP_N {EXP_N}")
    lines.append(f"#define PM_LOG_N {LOG_N}")
    lines.append(f"#define PM_LOG_OFF_BITS 0x{LOG_OFF_BITS:016x}ULL")
    lines.append("")
    for k, vals in series().items():
        lines.append(f"static const double {k}[{len(vals)}] = {{")
        lines += [f"  {_lit(v)}," for v in vals]
        lines.append("};")
    lines.append("")
    lines.append("/* 2^(j/N): hi, lo */")
    lines.append(f"static const double PM_EXP_T[{2 * EXP_N}] = {{")
    lines += [f"  {_lit(h)}, {_lit(l)}," for h, l in exp_table()]
    lines.append("};")
    lines.append("/* invc, -log(invc) hi, lo */")
    lines.append(f"static const double PM_LOG_T3[{3 * LOG_N}] = {{")
    lines += [f"  {_lit(a)}, {_lit(b)}, {_lit(c)}," for a, b, c in log_table()]
    lines.append("};")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    text = render()
    if sys.argv[1:] == ["--check"]:
        sys.exit(0 if HEADER.read_text() == text else 1)
    HEADER.write_text(text)
    print(HEADER)
