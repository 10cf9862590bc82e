"""XXH3-128 (seed 0, default secret) in plain Python, for rmw_zenoh entity GIDs.

rmw_zenoh hashes each liveliness token key with XXH3-128 (its ``simplified_xxhash3.cpp`` keeps
only the portable scalar path of the reference algorithm, so the values are the reference
ones) and uses the 16 bytes ``low64 LE + high64 LE`` as the entity's GID. wallsim hashes a few
short strings per robot, once, so speed does not matter and a new dependency is not worth it.
The test checks the result against values of the reference C implementation.
"""

from __future__ import annotations

import struct

_M64 = (1 << 64) - 1
_M32 = (1 << 32) - 1
_P32_1, _P32_2, _P32_3 = 0x9E3779B1, 0x85EBCA77, 0xC2B2AE3D
_P64_1, _P64_2, _P64_3 = 0x9E3779B185EBCA87, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9
_P64_4, _P64_5 = 0x85EBCA77C2B2AE63, 0x27D4EB2F165667C5
_PRIME_MX1, _PRIME_MX2 = 0x165667919E3779F9, 0x9FB21C651E98DF25

_SECRET = bytes.fromhex(
    "b8fe6c3923a44bbe7c01812cf721ad1cded46de9839097db7240a4a4b7b3671f"
    "cb79e64eccc0e578825ad07dccff7221b8084674f743248ee03590e6813a264c"
    "3c2852bb91c300cb88d0658b1b532ea371644897a20df94e3819ef46a9deacd8"
    "a8fa763fe39c343ff9dcbbc7c70b4f1d8a51e04bcdb45931c89f7ec9d9787364"
    "eac5ac8334d3ebc3c581a0fffa1363eb170ddd51b7f0da49d316552629d4689e"
    "2b16be587d47a1fc8ff8b8d17ad031ce45cb3a8f95160428afd7fbcabb4b407e"
)
_STRIPE = 64
_STRIPES_PER_BLOCK = (len(_SECRET) - _STRIPE) // 8
_BLOCK = _STRIPE * _STRIPES_PER_BLOCK


def _r64(data: bytes, i: int) -> int:
    return int.from_bytes(data[i:i + 8], "little")


def _r32(data: bytes, i: int) -> int:
    return int.from_bytes(data[i:i + 4], "little")


def _mul128(a: int, b: int) -> tuple[int, int]:
    product = a * b
    return product & _M64, product >> 64


def _fold(a: int, b: int) -> int:
    low, high = _mul128(a, b)
    return low ^ high


def _avalanche(h: int) -> int:
    h ^= h >> 37
    h = (h * _PRIME_MX1) & _M64
    return h ^ (h >> 32)


def _xxh64_avalanche(h: int) -> int:
    h ^= h >> 33
    h = (h * _P64_2) & _M64
    h ^= h >> 29
    h = (h * _P64_3) & _M64
    return h ^ (h >> 32)


def _mix16(data: bytes, i: int, s: int) -> int:
    return _fold(_r64(data, i) ^ _r64(_SECRET, s), _r64(data, i + 8) ^ _r64(_SECRET, s + 8))


def _mix32(acc: tuple[int, int], data: bytes, i1: int, i2: int, s: int) -> tuple[int, int]:
    low, high = acc
    low = (low + _mix16(data, i1, s)) & _M64
    low ^= (_r64(data, i2) + _r64(data, i2 + 8)) & _M64
    high = (high + _mix16(data, i2, s + 16)) & _M64
    high ^= (_r64(data, i1) + _r64(data, i1 + 8)) & _M64
    return low, high


def _finish_mid(acc: tuple[int, int], n: int) -> tuple[int, int]:
    low, high = acc
    h_low = (low + high) & _M64
    h_high = (low * _P64_1 + high * _P64_4 + n * _P64_2) & _M64
    return _avalanche(h_low), (-_avalanche(h_high)) & _M64


def _len_0to16(data: bytes, n: int) -> tuple[int, int]:
    if n > 8:
        flip_low = _r64(_SECRET, 32) ^ _r64(_SECRET, 40)
        flip_high = _r64(_SECRET, 48) ^ _r64(_SECRET, 56)
        in_low, in_high = _r64(data, 0), _r64(data, n - 8)
        m_low, m_high = _mul128(in_low ^ in_high ^ flip_low, _P64_1)
        m_low = (m_low + ((n - 1) << 54)) & _M64
        in_high ^= flip_high
        m_high = (m_high + in_high + (in_high & _M32) * (_P32_2 - 1)) & _M64
        m_low ^= int.from_bytes(m_high.to_bytes(8, "little"), "big")  # byte swap
        h_low, h_high = _mul128(m_low, _P64_2)
        h_high = (h_high + m_high * _P64_2) & _M64
        return _avalanche(h_low), _avalanche(h_high)
    if n >= 4:
        flip = _r64(_SECRET, 16) ^ _r64(_SECRET, 24)
        keyed = (_r32(data, 0) + (_r32(data, n - 4) << 32)) ^ flip
        m_low, m_high = _mul128(keyed, (_P64_1 + (n << 2)) & _M64)
        m_high = (m_high + (m_low << 1)) & _M64
        m_low ^= m_high >> 3
        m_low ^= m_low >> 35
        m_low = (m_low * _PRIME_MX2) & _M64
        m_low ^= m_low >> 28
        return m_low, _avalanche(m_high)
    if n:
        combined_low = (data[0] << 16) | (data[n >> 1] << 24) | data[n - 1] | (n << 8)
        swapped = int.from_bytes(combined_low.to_bytes(4, "little"), "big")
        combined_high = ((swapped << 13) | (swapped >> 19)) & _M32
        flip_low = _r32(_SECRET, 0) ^ _r32(_SECRET, 4)
        flip_high = _r32(_SECRET, 8) ^ _r32(_SECRET, 12)
        return (_xxh64_avalanche(combined_low ^ flip_low),
                _xxh64_avalanche(combined_high ^ flip_high))
    return (_xxh64_avalanche(_r64(_SECRET, 64) ^ _r64(_SECRET, 72)),
            _xxh64_avalanche(_r64(_SECRET, 80) ^ _r64(_SECRET, 88)))


def _len_17to128(data: bytes, n: int) -> tuple[int, int]:
    acc = ((n * _P64_1) & _M64, 0)
    if n > 32:
        if n > 64:
            if n > 96:
                acc = _mix32(acc, data, 48, n - 64, 96)
            acc = _mix32(acc, data, 32, n - 48, 64)
        acc = _mix32(acc, data, 16, n - 32, 32)
    acc = _mix32(acc, data, 0, n - 16, 0)
    return _finish_mid(acc, n)


def _len_129to240(data: bytes, n: int) -> tuple[int, int]:
    acc = ((n * _P64_1) & _M64, 0)
    for i in range(4):
        acc = _mix32(acc, data, 32 * i, 32 * i + 16, 32 * i)
    acc = (_avalanche(acc[0]), _avalanche(acc[1]))
    for i in range(4, n // 32):
        acc = _mix32(acc, data, 32 * i, 32 * i + 16, 3 + 32 * (i - 4))
    acc = _mix32(acc, data, n - 16, n - 32, 136 - 17 - 16)
    return _finish_mid(acc, n)


def _accumulate_stripe(acc: list[int], data: bytes, start: int, s: int) -> None:
    for lane in range(8):
        value = _r64(data, start + 8 * lane)
        key = value ^ _r64(_SECRET, s + 8 * lane)
        acc[lane ^ 1] = (acc[lane ^ 1] + value) & _M64
        acc[lane] = (acc[lane] + (key & _M32) * (key >> 32)) & _M64


def _scramble(acc: list[int]) -> None:
    s = len(_SECRET) - _STRIPE
    for lane in range(8):
        a = acc[lane]
        a ^= a >> 47
        a ^= _r64(_SECRET, s + 8 * lane)
        acc[lane] = (a * _P32_1) & _M64


def _merge(acc: list[int], s: int, start: int) -> int:
    result = start
    for i in range(4):
        result += _fold(acc[2 * i] ^ _r64(_SECRET, s + 16 * i),
                        acc[2 * i + 1] ^ _r64(_SECRET, s + 16 * i + 8))
    return _avalanche(result & _M64)


def _long(data: bytes, n: int) -> tuple[int, int]:
    acc = [_P32_3, _P64_1, _P64_2, _P64_3, _P64_4, _P32_2, _P64_5, _P32_1]
    blocks = (n - 1) // _BLOCK
    for b in range(blocks):
        for stripe in range(_STRIPES_PER_BLOCK):
            _accumulate_stripe(acc, data, b * _BLOCK + stripe * _STRIPE, stripe * 8)
        _scramble(acc)
    for stripe in range(((n - 1) - _BLOCK * blocks) // _STRIPE):
        _accumulate_stripe(acc, data, blocks * _BLOCK + stripe * _STRIPE, stripe * 8)
    _accumulate_stripe(acc, data, n - _STRIPE, len(_SECRET) - _STRIPE - 7)
    return (_merge(acc, 11, (n * _P64_1) & _M64),
            _merge(acc, len(_SECRET) - 64 - 11, ~(n * _P64_2) & _M64))


def xxh3_128(data: bytes) -> tuple[int, int]:
    """XXH3-128 of ``data`` with seed 0: ``(low64, high64)``."""
    n = len(data)
    if n <= 16:
        return _len_0to16(data, n)
    if n <= 128:
        return _len_17to128(data, n)
    if n <= 240:
        return _len_129to240(data, n)
    return _long(data, n)


def xxh3_128_le(data: bytes) -> bytes:
    """The 16 bytes rmw_zenoh stores as a GID: low64 then high64, both little-endian."""
    return struct.pack("<QQ", *xxh3_128(data))
