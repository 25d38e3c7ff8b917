"""Password hashes for the gateways' users: scrypt, stored as ``scrypt$N$r$p$<salt>$<hash>``.

scrypt (:func:`hashlib.scrypt`, the standard library's memory-hard KDF) with N = 2^14, r = 8,
p = 1 (16 MiB, tens of ms per check), as Python's documentation and OWASP's minimum suggest;
the parameters are stored with each hash, so a stronger cost later still checks old ones.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import os
import re

SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**14, 8, 1
_SALT_BYTES, _KEY_BYTES = 16, 32
#: what a stored hash looks like (a file holding anything else is refused when it is read)
HASH_FORMAT = re.compile(r"^scrypt\$\d+\$\d+\$\d+\$[A-Za-z0-9+/=]+\$[A-Za-z0-9+/=]+$")
#: the most memory one check may take (a hand-edited N of 2^30 must not exhaust the host)
_MAX_MEMORY = 256 * 1024 * 1024


def hash_password(password: str) -> str:
    """A new scrypt hash of ``password`` with a random salt."""
    salt = os.urandom(_SALT_BYTES)
    key = _scrypt(password, salt, SCRYPT_N, SCRYPT_R, SCRYPT_P, _KEY_BYTES)
    return "$".join(["scrypt", str(SCRYPT_N), str(SCRYPT_R), str(SCRYPT_P),
                     base64.b64encode(salt).decode(), base64.b64encode(key).decode()])


def check_password(password: str, stored: str) -> bool:
    """Whether ``password`` matches the ``stored`` hash (compared in constant time); a hash
    that is malformed or asks for more than 256 MiB matches nothing."""
    if not HASH_FORMAT.match(stored):
        return False
    _, n, r, p, salt, key = stored.split("$")
    try:
        expected = base64.b64decode(key, validate=True)
        raw_salt = base64.b64decode(salt, validate=True)
        actual = _scrypt(password, raw_salt, int(n), int(r), int(p), len(expected))
    except (binascii.Error, ValueError, MemoryError):
        return False
    return hmac.compare_digest(actual, expected)


def _scrypt(password: str, salt: bytes, n: int, r: int, p: int, length: int) -> bytes:
    memory = 2 * 128 * r * (n + p + 2)
    if memory > _MAX_MEMORY or length == 0:
        raise ValueError("scrypt parameters out of range")
    return hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=length,
                          maxmem=memory)
