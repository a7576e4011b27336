"""Text tables written fast: a compiled writer whose bytes are ``np.savetxt``'s.

:func:`write_table` writes rows exactly as ``np.savetxt(fh, table, fmt=fmt, delimiter=d)``
does (the same bytes: ``tests/test_import_text.py`` compares them), five to seven times faster
(1 M rows of KF-GINS's IMU columns: about 0.6 s against 3.2 s). A compiled kernel
(:func:`_format_rows`) formats the plain conversions ``%.Pf``, ``%.Pe``, ``%.Pg`` and ``%d``
(no flags, no width) of a block of rows at once. Python's ``%`` rounds the exact binary value
of a float to ``P`` digits, half to even; the kernel computes ``|x| 10^s`` as a double-double
(exact for ``0 <= s <= 22``, relative error below 1e-30 up to ``|s| = 44``) and rounds that,
and leaves to Python's own ``%`` every row holding a value it cannot decide: within 1e-7 of a
tie (exact ties included; two values in ten million at random), out of its range (above
4e18 once scaled, or ``|s| > 44``). Those rows, and every row of a format with anything else
(``%10.3f``, ``%s``...), are formatted by ``fmt % row`` and spliced in, so every byte is
Python's. The kernel compiles once per machine (numba's cache, about 3 s).

The reader is :mod:`.textread` (it shares the double-double arithmetic here).
"""

from __future__ import annotations

import math
import re

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import leading_zeros

__all__ = ["write_table", "TextTableError"]

#: Rows formatted per kernel call (bounds the output buffer: about 140 bytes a row for KF-GINS's IMU).
_BLOCK_ROWS = 1 << 16
#: A rounding closer than this to a tie (in units of the last digit) is left to Python.
_TIE_TOL = 1e-7
_KIND = {"f": 0, "F": 0, "e": 1, "g": 2, "d": 3, "i": 3}
_SPEC = re.compile(r"%(?:\.(\d+))?([fegdi])")
_ANY_SPEC = re.compile(r"%[-+ #0-9.*]*[a-zA-Z%]")
_P10 = np.array([10.0**k for k in range(23)])  # exact doubles
_I10 = np.array([10**k for k in range(19)], dtype=np.int64)
_U10S = np.array([10**k for k in range(20)], dtype=np.uint64)
_WORDS = np.frombuffer(b"naninf", dtype=np.uint8).copy()
_DIG2 = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), dtype=np.uint8).copy()  # "00" .. "99"
_SPLIT = 134217729.0  # 2^27 + 1, Dekker's split


class TextTableError(ValueError):
    """A text table that cannot be read; the message is one line naming the file, the line and the fix."""


# --------------------------------------------------------------------------------------------
# Writing: the compiled formatter
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _two_prod(a, b):
    """``a b = p + e`` exactly (Dekker; no overflow for the magnitudes used here)."""
    p = a * b
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e


@njit(cache=True, error_model="numpy")
def _fast_two_sum(a, b):
    s = a + b
    return s, b - (s - a)


@njit(cache=True, error_model="numpy")
def _dd_mul(hi, lo, c):
    """(hi + lo) * c as a double-double (c an exact power of ten)."""
    p, e = _two_prod(hi, c)
    return _fast_two_sum(p, e + lo * c)


@njit(cache=True, error_model="numpy")
def _dd_div(hi, lo, d):
    """(hi + lo) / d as a double-double."""
    q1 = hi / d
    p, e = _two_prod(q1, d)
    r = ((hi - p) - e) + lo
    return _fast_two_sum(q1, r / d)


@njit(cache=True, error_model="numpy")
def _scaled(ax, s):
    """``ax 10^s`` (ax >= 0, |s| <= 44) as a double-double: exact for 0 <= s <= 22."""
    if s >= 0:
        if s <= 22:
            return _two_prod(ax, _P10[s])
        hi, lo = _two_prod(ax, _P10[22])
        return _dd_mul(hi, lo, _P10[s - 22])
    if s >= -22:
        return _dd_div(ax, 0.0, _P10[-s])
    hi, lo = _dd_div(ax, 0.0, _P10[22])
    return _dd_div(hi, lo, _P10[-s - 22])


@njit(cache=True, error_model="numpy")
def _round_scaled(ax, s):
    """``(floor(v), up)`` of ``v = ax 10^s``, ``up`` 1 if ``v`` rounds up (half to even on the
    exact value); ``(-1, 0)`` if that is undecidable here."""
    if s > 44 or s < -44:
        return np.int64(-1), 0
    hi, lo = _scaled(ax, s)
    if not hi < 4.0e18:
        return np.int64(-1), 0
    # integer part in int64 (above 2^53 the doubles near hi are not consecutive integers)
    fl = math.floor(hi)
    fl2 = math.floor(lo)
    n = np.int64(fl) + np.int64(fl2)
    r = (hi - fl) + (lo - fl2)  # each part in [0, 1) (the first exact, the second to 1e-16)
    if r >= 1.0:
        n += 1
        r -= 1.0
    if abs(r - 0.5) < _TIE_TOL:
        return np.int64(-1), 0
    return n, 1 if r > 0.5 else 0


_U1, _U10, _U100, _U48 = np.uint64(1), np.uint64(10), np.uint64(100), np.uint64(48)
_U1E4, _U1E6, _U1E8 = np.uint64(10**4), np.uint64(10**6), np.uint64(10**8)


@njit(cache=True, error_model="numpy")
def _ndigits(u):
    """Decimal digits of the uint64 ``u`` (1 for 0), from its bit length."""
    bits = 64 - np.int64(leading_zeros(u | _U1))
    t = (bits * 1233) >> 12  # floor(bits log10(2)), at most one too many
    nd = t + 1 - (1 if u < _U10S[t] else 0)
    return nd if nd > 1 else 1


@njit(cache=True, error_model="numpy")
def _decimal_exponent(ax, digits):
    """``(n, e)``: ``ax`` (> 0) rounded to ``digits`` significant digits is ``n 10^(e - digits + 1)``,
    ``10^(digits-1) <= n < 10^digits``; ``n = -1`` if undecidable here."""
    e = int(math.floor(math.log10(ax)))
    lo, hi = _I10[digits - 1], _I10[digits]
    for _ in range(3):  # log10 may be one off near a power of ten
        n, up = _round_scaled(ax, digits - 1 - e)
        if n < 0:
            return np.int64(-1), 0
        if n < lo:
            e -= 1
        elif n >= hi:
            e += 1
        elif n + up == hi:  # 9.99...95 rounds up to the next power of ten
            return lo, e + 1
        else:
            return n + up, e
    return np.int64(-1), 0


# What _layout decides, and _format_rows writes: the digits (``u``, ``nd`` of them, a point
# before the last ``frac``), then an exponent (_EXP), or "0." and zeros first (_SMALL), or zeros
# after (_ZEROS); NaN and infinity are words.
_FALLBACK, _DIGITS, _EXP, _SMALL, _ZEROS, _NAN, _INF = -1, 0, 1, 2, 3, 4, 5


@njit(cache=True, error_model="numpy", inline="always")
def _layout(x, kind, prec):
    """How Python's ``%`` writes ``x`` with conversion ``kind`` (0 f, 1 e, 2 g, 3 d) and
    precision ``prec``: ``(layout, negative, u, nd, frac, e)``; ``layout`` -1: leave it to Python."""
    none = np.uint64(0)
    if kind == 3:  # %d: int(x), truncated toward zero
        if not abs(x) < 4.0e18:
            return _FALLBACK, False, none, 0, 0, 0
        n = np.int64(x)
        u = np.uint64(-n if n < 0 else n)
        return _DIGITS, n < 0, u, _ndigits(u), 0, 0
    if x != x:
        return _NAN, False, none, 0, 0, 0
    neg = x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0)
    ax = abs(x)
    if ax == math.inf:
        return _INF, neg, none, 0, 0, 0
    if kind == 0:  # %.Pf
        if prec > 18:
            return _FALLBACK, False, none, 0, 0, 0
        n, up = _round_scaled(ax, prec)
        if n < 0:
            return _FALLBACK, False, none, 0, 0, 0
        u = np.uint64(n + up)
        nd = _ndigits(u)
        return _DIGITS, neg, u, nd if nd > prec else prec + 1, prec, 0
    if kind == 1:  # %.Pe
        if prec > 17:
            return _FALLBACK, False, none, 0, 0, 0
        if ax == 0.0:
            return _EXP, neg, none, prec + 1, prec, 0
        n, e = _decimal_exponent(ax, prec + 1)
        if n < 0:
            return _FALLBACK, False, none, 0, 0, 0
        return _EXP, neg, np.uint64(n), prec + 1, prec, e
    # %.Pg: P significant digits, fixed notation if -4 <= exponent < P, trailing zeros removed
    p = prec if prec > 0 else 1
    if p > 18:
        return _FALLBACK, False, none, 0, 0, 0
    if ax == 0.0:
        return _DIGITS, neg, none, 1, 0, 0
    n, e = _decimal_exponent(ax, p)
    if n < 0:
        return _FALLBACK, False, none, 0, 0, 0
    nd = p
    while nd > 1 and n % 10 == 0:
        n //= 10
        nd -= 1
    u = np.uint64(n)
    if e < -4 or e >= p:
        return _EXP, neg, u, nd, nd - 1, e
    if e < 0:
        return _SMALL, neg, u, nd, 0, -e - 1
    if nd <= e + 1:
        return _ZEROS, neg, u, nd, 0, e + 1 - nd
    return _DIGITS, neg, u, nd, nd - e - 1, 0


@njit(cache=True, error_model="numpy", inline="always")
def _put8(out, p, c):
    """The 8 digits of ``c < 10^8`` (uint64, zero-padded) at ``out[p:p+8]``; the divisions are
    by constants and independent of each other (no chain of dependent divisions)."""
    a = np.intp(c // _U1E6)
    b = np.intp((c // _U1E4) % _U100)
    d = np.intp((c // _U100) % _U100)
    e = np.intp(c % _U100)
    out[p] = _DIG2[a + a]
    out[p + 1] = _DIG2[a + a + 1]
    out[p + 2] = _DIG2[b + b]
    out[p + 3] = _DIG2[b + b + 1]
    out[p + 4] = _DIG2[d + d]
    out[p + 5] = _DIG2[d + d + 1]
    out[p + 6] = _DIG2[e + e]
    out[p + 7] = _DIG2[e + e + 1]


@njit(cache=True, error_model="numpy", inline="always")
def _put_rev(out, end, u, count):
    """Write the ``count`` lowest decimal digits of the uint64 ``u`` so they end at ``end``
    (eight, then two at a time, from the right); return ``u // 10^count``."""
    p = end
    while count >= 8:
        q = u // _U1E8
        p -= 8
        _put8(out, p, u - q * _U1E8)
        u = q
        count -= 8
    while count >= 2:
        q = u // _U100
        r = np.intp(u - q * _U100)
        p -= 2
        out[p] = _DIG2[r + r]
        out[p + 1] = _DIG2[r + r + 1]
        u = q
        count -= 2
    if count == 1:
        q = u // _U10
        out[p - 1] = np.uint8(_U48 + (u - q * _U10))
        u = q
    return u


@njit(cache=True, error_model="numpy")
def _format_rows(table, kinds, precs, lits, lit_off, out, row_end, bad):
    """Format every row of ``table`` into ``out`` (literal ``j`` before column ``j``, the last
    one, with the newline, after the row); a row the kernel cannot do is left empty and flagged
    in ``bad``. ``row_end[i]`` is the end of row ``i`` in ``out``; returns the bytes used."""
    n, k = table.shape
    pos = 0
    for i in range(n):
        start = pos
        for j in range(k + 1):
            for c in range(lit_off[j], lit_off[j + 1]):
                out[pos] = lits[c]
                pos += 1
            if j == k:
                break
            layout, neg, u, nd, frac, e = _layout(table[i, j], kinds[j], precs[j])
            if layout < 0:
                bad[i] = True
                break
            if neg:
                out[pos] = 45  # -
                pos += 1
            if layout == _NAN or layout == _INF:
                word = 0 if layout == _NAN else 3
                for c in range(3):
                    out[pos + c] = _WORDS[word + c]
                pos += 3
                continue
            if layout == _SMALL:  # 0.000 before the digits
                out[pos] = 48
                out[pos + 1] = 46
                pos += 2
                for _ in range(e):
                    out[pos] = 48
                    pos += 1
            if frac == 0:
                _put_rev(out, pos + nd, u, nd)
                pos += nd
            else:  # the point before the last frac digits
                end = pos + nd + 1
                u = _put_rev(out, end, u, frac)
                out[end - frac - 1] = 46
                _put_rev(out, end - frac - 1, u, nd - frac)
                pos = end
            if layout == _ZEROS:
                for _ in range(e):
                    out[pos] = 48
                    pos += 1
            elif layout == _EXP:
                out[pos] = 101  # e
                out[pos + 1] = 45 if e < 0 else 43
                ae = -e if e < 0 else e
                ne = 2 if ae < 100 else 3
                _put_rev(out, pos + 2 + ne, np.uint64(ae), ne)
                pos += 2 + ne
        if bad[i]:
            pos = start
        row_end[i] = pos
    return pos


# --------------------------------------------------------------------------------------------
# Writing: np.savetxt's format handling, then the kernel per block
# --------------------------------------------------------------------------------------------


def _row_format(fmt, ncol: int, delimiter: str) -> str:
    """The one-row ``%`` format np.savetxt builds from ``fmt`` (its rules and its errors)."""
    if type(fmt) in (list, tuple):
        if len(fmt) != ncol:
            raise AttributeError(f"fmt has wrong shape.  {fmt}")
        return delimiter.join(fmt)
    if isinstance(fmt, str):
        n = fmt.count("%")
        if n == 1:
            return delimiter.join([fmt] * ncol)
        if n != ncol:
            raise ValueError(f"fmt has wrong number of % formats:  {fmt}")
        return fmt
    raise ValueError(f"invalid fmt: {fmt!r}")


def _compile(row_fmt: str, ncol: int, newline: str):
    """``(kinds, precs, lits, lit_off)`` for the kernel, or None if the format has anything else
    than plain ``%.Pf %.Pe %.Pg %d`` conversions (flags, widths, ``%s``...)."""
    pieces, kinds, precs, last = [], [], [], 0
    for m in _ANY_SPEC.finditer(row_fmt):
        s = _SPEC.fullmatch(m.group(0))
        if s is None:
            return None
        pieces.append(row_fmt[last:m.start()])
        kinds.append(_KIND[s.group(2)])
        precs.append(6 if s.group(1) is None else int(s.group(1)))
        last = m.end()
    pieces.append(row_fmt[last:] + newline)
    if len(kinds) != ncol or not all(p.isascii() for p in pieces):
        return None
    raw = [p.encode("ascii") for p in pieces]
    lit_off = np.cumsum([0] + [len(r) for r in raw]).astype(np.int64)
    lits = np.frombuffer(b"".join(raw) or b"\0", dtype=np.uint8)[: lit_off[-1]].copy()
    return np.array(kinds, np.int64), np.array(precs, np.int64), lits, lit_off


def _row_bound(kinds, precs, lit_off) -> int:
    """Bytes a row can take at most."""
    width = {0: 22, 1: 10, 2: 12, 3: 21}
    return int(sum(width[int(k)] + int(p) for k, p in zip(kinds, precs, strict=True)) + lit_off[-1])


def _text(table: np.ndarray, row_fmt: str, compiled, newline: str) -> str:
    line = row_fmt + newline
    if compiled is None:
        return (line * len(table)) % tuple(table.ravel().tolist())
    kinds, precs, lits, lit_off = compiled
    n = len(table)
    out = np.empty(n * _row_bound(kinds, precs, lit_off), dtype=np.uint8)
    row_end = np.empty(n, dtype=np.int64)
    bad = np.zeros(n, dtype=np.bool_)
    used = _format_rows(table, kinds, precs, lits, lit_off, out, row_end, bad)
    buf = out[:used].tobytes()
    if not bad.any():
        return buf.decode("ascii")
    parts, start = [], 0
    for i in np.flatnonzero(bad):
        end = int(row_end[i])  # the bad row is empty: it ends where it starts
        parts.append(buf[start:end].decode("ascii"))
        parts.append(line % tuple(table[i].tolist()))
        start = end
    parts.append(buf[start:].decode("ascii"))
    return "".join(parts)


def write_table(fh, table, fmt, delimiter: str = " ", newline: str = "\n") -> None:
    """Write ``table`` (n, k) to the open file ``fh`` as ``np.savetxt(fh, table, fmt, delimiter,
    newline)`` would (the same bytes and errors for a bad ``fmt``), but compiled.

    ``fmt``: one ``%`` format for every column, a list of one per column, or a whole row's format.
    ``fh`` may be a text or a binary file (latin-1, as np.savetxt writes it).
    """
    table = np.asarray(table, dtype=np.float64)
    if table.ndim == 1:
        table = table[:, None]
    if table.ndim != 2:
        raise ValueError(f"Expected 1D or 2D array, got {table.ndim}D array instead")
    row_fmt = _row_format(fmt, table.shape[1], delimiter)
    compiled = _compile(row_fmt, table.shape[1], newline)
    for i in range(0, len(table), _BLOCK_ROWS):
        text = _text(np.ascontiguousarray(table[i:i + _BLOCK_ROWS]), row_fmt, compiled, newline)
        try:
            fh.write(text)
        except TypeError:  # a binary file, as np.savetxt's WriteWrap handles it
            fh.write(text.encode("latin1"))
