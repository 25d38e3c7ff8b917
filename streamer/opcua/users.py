"""Who an OPC UA session is: password hashes, the users file, client certificates, roles.

Passwords are stored as scrypt hashes (:func:`hashlib.scrypt`, the standard library's
memory-hard KDF): ``scrypt$N$r$p$<salt>$<hash>``, base64. Two roles: ``viewer`` may read,
browse and subscribe; ``operator`` may also call the methods (move, submit, cancel, stop,
resume). Anonymous sessions, when the settings let them in at all, are viewers. Nobody writes
a variable: the gateway's values are the daemon's, changed through its methods only.

asyncua knows three roles (Admin, User, Anonymous); an operator is its Admin and a viewer its
User, and :class:`RoleRuleset` decides which requests each may send, in place of asyncua's
own ruleset (which lets a User write and call, and an Admin add nodes).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from asyncua import ua
from asyncua.crypto import uacrypto
from asyncua.crypto.permission_rules import (
    USER_TYPES,
    PermissionRuleset,
    SimpleRoleRuleset,
    User,
    UserRole,
)
from asyncua.server.user_managers import UserManager

from cfstream.streamer.opcua_config import UserEntry
from cfstream.streamer.passwords import check_password, hash_password

log = logging.getLogger("cfstream.opcua")


ROLE_OF = {"operator": UserRole.Admin, "viewer": UserRole.User}

_CALL_REQUEST = ua.NodeId(ua.Int32(ua.ObjectIds.CallRequest_Encoding_DefaultBinary))
_READ = frozenset(ua.NodeId(ua.Int32(t)) for t in USER_TYPES) - {
    ua.NodeId(ua.Int32(ua.ObjectIds.WriteRequest_Encoding_DefaultBinary)), _CALL_REQUEST}
_CALL = _READ | {_CALL_REQUEST}


#: checked for an unknown user, so that a wrong name costs the same time as a wrong password
_DUMMY = hash_password("")


class RoleRuleset(SimpleRoleRuleset):  # asyncua's setter takes this class
    """Which requests a session may send: viewers and anonymous ones read, browse and
    subscribe; operators also call methods; nobody writes (asyncua answers
    BadUserAccessDenied)."""

    def __init__(self) -> None:  # not asyncua's table
        self._allowed = {UserRole.Admin: _CALL, UserRole.User: _READ,
                         UserRole.Anonymous: _READ}

    def check_validity(self, user: User, action_type_id: ua.NodeId, body: Any) -> bool:
        return action_type_id in self._allowed.get(user.role, frozenset())


class DenyAll(PermissionRuleset):
    """No request at all (asyncua lets discovery and session set-up through before asking)."""

    def check_validity(self, user: User, action_type_id: ua.NodeId, body: Any) -> bool:
        return False


class Users(UserManager):
    """asyncua's user manager over the users file, the client certificates and the
    anonymous setting: :meth:`get_user` gives a session its role, or None (refused)."""

    def __init__(self, passwords: Mapping[str, UserEntry],
                 certificates: Mapping[bytes, tuple[str, str]], anonymous: bool) -> None:
        self._passwords = dict(passwords)
        self._certificates = dict(certificates)  # DER -> (name, role)
        self._anonymous = anonymous

    def get_user(self, iserver: Any, username: str | None = None, password: str | None = None,
                 certificate: Any = None) -> User | None:
        if username is not None:
            entry = self._passwords.get(username)
            if not check_password(password or "", entry.password if entry else _DUMMY) or (
                    entry is None):
                log.warning("opcua: refused user %r (unknown user or wrong password)",
                            username)
                return None
            return User(role=ROLE_OF[entry.role], name=username)
        # asyncua passes the channel's client certificate for every token on a signed
        # channel, so a certificate alone does not say it was the identity presented: a
        # known one logs in as its user, any other session is anonymous (if let in)
        if certificate is not None:
            der = certificate if isinstance(certificate, bytes) else uacrypto.der_from_x509(
                certificate)
            known = self._certificates.get(der)
            if known is not None:
                return User(role=ROLE_OF[known[1]], name=known[0])
        if not self._anonymous:
            log.warning("opcua: refused a session without a known user or certificate")
            return None
        return User(role=UserRole.Anonymous)


async def load_certificates(entries: list[tuple[str, str, str | None]]
                            ) -> dict[bytes, tuple[str, str]]:
    """The client certificates (path, role, name) as DER -> (name, role)."""
    known = {}
    for path, role, name in entries:
        cert = await uacrypto.load_certificate(path)
        known[uacrypto.der_from_x509(cert)] = (name or Path(path).name, role)
    return known
