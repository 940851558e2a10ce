"""
Authenticated, sane actor weights and learning data: key files, the MACs and the gates.

No rclpy, no torch.  DDS Security (SROS2) is not available in the Fast DDS wheels this package
runs on, so a weight message and a transition batch prove their origin with a keyed MAC:
HMAC-SHA256 (Python's :mod:`hmac`, RFC 2104) with a key file that the trainer and the
controllers share.  doc/threat_model.md says what this covers and what it does not.

**The weight MAC** covers, in this order (:func:`weights_mac`): a domain string, the trainer's
id, its epoch (a run counter, ns since 1970 at the trainer's start), the time of signing (ns
since 1970, the trainer's clock), the weight layout (the (label, size, stride) of every block,
JSON) and the flat weight vector (float64 little-endian bytes; the vector holds the version in
``data[2]``).  It travels in one extra ``MultiArrayDimension`` after the weight blocks
(:func:`sign_layout`)::

    label  = 'auth:hmac-sha256:v2;trainer=<id>;epoch=<epoch>;time=<ns>;mac=<64 hex digits>'
    size   = 0
    stride = len(data)

**Freshness**: the trainer re-signs its latched weights with the current time every second
(its ``weights_heartbeat``), and the gate takes only weights signed within ``max_age``
(:data:`MAX_AGE_S` = 30 s) of the controller's own clock (:meth:`WeightGate.check`), so a
genuine message of an older trainer run (a bag holds them) cannot start a controller.  A
signed time, rather than a challenge the trainer must answer, because it needs no topic back
to the trainer, works for any number of controllers joining late (a latched message answers
them all) and keeps the trainer's publishing independent of who listens; its price is that the
hosts' clocks must agree within the window (one host: always; several: NTP/chrony).

**The transition MAC** (:func:`sign_transitions`, :func:`verify_transitions`) is the same
HMAC-SHA256 under the same key with another domain string (so neither MAC can stand for the
other), over the time of sending, the batch's layout (which holds its source label
'actor=<id>;session=<s>;seq=<n>', :mod:`.live`) and its rows; it travels in a fourth dim::

    label  = 'auth:hmac-sha256:t1;time=<ns>;mac=<64 hex digits>'
    size   = 0
    stride = len(data)

The trainer checks the MAC, the time against its clock and the sequence numbers per source
(:class:`.online.SourceBook`).

**Keys** (:func:`load_key`): a text file holding at least 32 random bytes as hex (64 or more
hex digits; whitespace ignored), readable by the user only (0600).  ``weights_key --output
PATH`` (:mod:`nnftsmc_ros.tools.weights_key`) makes one.  The default path is
:func:`default_key_path` (``$ROS_HOME/nnftsmc_ros/weights.key``, ROS_HOME defaulting to
``~/.ros``); a trainer creates it if it is missing (:func:`ensure_key`), so that one user's
processes on one host share a key with no set-up, and a controller waits for it.  Several hosts
need the same file copied to each.

**The gate** (:class:`WeightGate`), in the controller, takes a candidate only if, cheapest
checks first: its size fits the controller's own network (:meth:`WeightGate.check`), it
carries a valid MAC under the controller's key (or, only with ``allow_unsigned`` and no key,
no MAC at all), it was signed within ``max_age`` of the controller's clock, its (epoch,
version) is newer than the last accepted (a new epoch — a
restarted trainer — may restart the version count; an old or equal one is refused), it is a
valid weight vector of the same network shape and input transform (none, clip or tanh), its
a_max does not exceed the controller's and
no parameter exceeds :data:`MAX_PARAMETER`, and its actions on the last observed states are
finite and, per joint, either within ``max_change`` (RMS, normalised units, default
:data:`MAX_CHANGE` = 0.5 of the range [-1, 1]) of the running actor's, or — where the
controller knows the hindsight needed compensation u* of those states (it records
transitions) — no further from u* than the running actor's plus :data:`U_STAR_SLACK` (RMS).
So small steps of a trainer pass, and so do large improvements (the first trained actor
after an untrained one moved the actions by RMS 2.0, the whole range, in 100 warm-start
updates), while a large change that also tracks u* worse (a diverged actor) is refused; a
trainer that improves cannot be locked out.
"""

from dataclasses import dataclass
import hashlib
import hmac
import json
import math
import os
import re
import time

import numpy as np

from .compensator import (ActorWeights, FORMAT_MAGIC, FORMAT_VERSION_PRIOR, NumpyActors, OBS_DIM,
                          WeightError)
from ..files import read_regular

#: Scheme of the auth dim's label (changing the MAC's content changes the version).
AUTH_SCHEME = 'auth:hmac-sha256:v2'
#: Domain separation string, first in the MAC's input.
MAC_DOMAIN = b'nnftsmc_ros actor weights v2\0'
#: Scheme of a transition batch's auth dim.
TRANSITION_SCHEME = 'auth:hmac-sha256:t1'
#: Domain separation string of the transition MAC.
TRANSITION_DOMAIN = b'nnftsmc_ros transitions v1\0'
#: Default largest |receiver's clock - signing time| of a weight message or batch taken, s.
MAX_AGE_S = 30.0
#: Shortest key, bytes.
MIN_KEY_BYTES = 32
#: Largest |parameter| of an actor the controller takes (trained actors hold O(1) values).
MAX_PARAMETER = 1e4
#: Default largest RMS difference (per joint, normalised action) between the candidate's and
#: the running actor's actions on the recent states.
MAX_CHANGE = 0.5
#: Largest increase (RMS per joint, normalised action) of the distance to the hindsight u*
#: that a change beyond ``max_change`` may bring.
U_STAR_SLACK = 0.05
_ID = re.compile(r'^[A-Za-z0-9_./-]{1,64}$')
_LABEL = re.compile(r'^auth:hmac-sha256:v2;trainer=([A-Za-z0-9_./-]{1,64});epoch=(\d{1,20});'
                    r'time=(\d{1,20});mac=([0-9a-f]{64})$')
_TLABEL = re.compile(r'^auth:hmac-sha256:t1;time=(\d{1,20});mac=([0-9a-f]{64})$')


class AuthError(WeightError):
    """A weight message whose origin cannot be established; the message says why."""


def default_key_path():
    """Return ``$ROS_HOME/nnftsmc_ros/weights.key`` (ROS_HOME defaults to ``~/.ros``)."""
    home = os.environ.get('ROS_HOME') or os.path.join(os.path.expanduser('~'), '.ros')
    return os.path.join(home, 'nnftsmc_ros', 'weights.key')


def generate_key(path, overwrite=False):
    """
    Write a new random key (32 bytes, hex) to ``path`` with mode 0600; return the path.

    Created atomically (a temporary file linked into place): a concurrent reader sees no file
    or the whole key.  Raises FileExistsError if ``path`` exists and not ``overwrite``.
    """
    path = os.path.abspath(os.path.expanduser(path))
    os.makedirs(os.path.dirname(path), mode=0o700, exist_ok=True)
    tmp = f'{path}.{os.getpid()}.tmp'
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(os.urandom(MIN_KEY_BYTES).hex() + '\n')
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)  # fails if path exists
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def ensure_key(path):
    """Create the key file ``path`` if it is missing; return True if it was created."""
    try:
        generate_key(path)
    except FileExistsError:
        return False
    return True


def load_key(path):
    """
    Return the key bytes of a key file; raise AuthError with the reason.

    The file holds hex digits (whitespace ignored), at least :data:`MIN_KEY_BYTES` bytes, and
    must not be readable or writable by group or others.  It must be a regular file (a FIFO
    or a device is refused, never read: reading one would block the node).
    """
    path = os.path.expanduser(path)
    try:
        st = os.stat(path)
        text = ''.join(read_regular(path, max_bytes=4096).decode('ascii').split())
    except (OSError, UnicodeDecodeError) as exc:
        raise AuthError(f'cannot read key file {path}: {exc}') from None
    if st.st_mode & 0o077:
        raise AuthError(f'key file {path} is accessible to group or others (mode '
                        f'{st.st_mode & 0o777:o}); chmod 600 it')
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise AuthError(f'key file {path} does not hold hex digits') from None
    if len(key) < MIN_KEY_BYTES:
        raise AuthError(f'key file {path} holds {len(key)} bytes, at least {MIN_KEY_BYTES} '
                        'needed')
    return key


def _dims_json(dims):
    return json.dumps([[str(a), int(b), int(c)] for a, b, c in dims], separators=(',', ':'))


def _mac(key, domain, header, data, dims):
    """Return HMAC-SHA256 hex of domain, header (str), layout JSON and float64 LE data."""
    data = np.ascontiguousarray(np.asarray(data, dtype='<f8'))
    m = hmac.new(key, domain, hashlib.sha256)
    m.update(header.encode())
    m.update(_dims_json(dims).encode() + b'\0')
    m.update(data.tobytes())
    return m.hexdigest()


def _now_ns(now_ns):
    return time.time_ns() if now_ns is None else int(now_ns)


def weights_mac(key, data, dims, trainer_id, epoch, stamp_ns):
    """Return the HMAC-SHA256 hex digest of a weight vector, its layout, trainer, epoch, time."""
    return _mac(key, MAC_DOMAIN, f'{trainer_id}\0{int(epoch)}\0{int(stamp_ns)}\0', data, dims)


def sign_layout(key, data, dims, trainer_id, epoch, stamp_ns=None):
    """Return ``dims`` with the auth dim appended, signed at ``stamp_ns`` (default: now)."""
    if not _ID.match(str(trainer_id)):
        raise ValueError(f'trainer id {trainer_id!r}: 1-64 of A-Z a-z 0-9 _ . / -')
    if int(epoch) < 0:
        raise ValueError(f'epoch must be >= 0, got {epoch!r}')
    stamp_ns = _now_ns(stamp_ns)
    digest = weights_mac(key, data, dims, trainer_id, epoch, stamp_ns)
    label = f'{AUTH_SCHEME};trainer={trainer_id};epoch={int(epoch)};time={stamp_ns};mac={digest}'
    return list(dims) + [(label, 0, int(np.asarray(data).size))]


def _split_label(dims, pattern, expected):
    """Return (dims before a trailing auth dim, its regex match or None); AuthError if bad."""
    dims = list(dims)
    if not dims or not str(dims[-1][0]).startswith('auth:'):
        return dims, None
    label = str(dims[-1][0])
    match = pattern.match(label)
    if match is None:
        raise AuthError(f'malformed auth label {label[:120]!r} (expected {expected!r})')
    return dims[:-1], match


def split_auth(dims):
    """Return (weight dims, (trainer, epoch, time ns, mac) or None) of a received layout."""
    dims, match = _split_label(dims, _LABEL, f'{AUTH_SCHEME};trainer=..;epoch=..;time=..;'
                               'mac=..')
    if match is None:
        return dims, None
    return dims, (match.group(1), int(match.group(2)), int(match.group(3)), match.group(4))


def verify(key, data, dims):
    """
    Return (weight dims, trainer, epoch, time ns) of a signed weight message; AuthError if not.

    The MAC is compared in constant time (:func:`hmac.compare_digest`).  The time is the
    signer's; :meth:`WeightGate.check` compares it with the receiver's clock.
    """
    weight_dims, auth = split_auth(dims)
    if auth is None:
        raise AuthError('unsigned weights (no auth dim)')
    trainer, epoch, stamp, digest = auth
    if int(dims[-1][2]) != int(np.asarray(data).size):
        raise AuthError('auth dim does not match the vector size')
    want = weights_mac(key, data, weight_dims, trainer, epoch, stamp)
    if not hmac.compare_digest(want, digest):
        raise AuthError(f'bad MAC (wrong key, or weights altered) from trainer {trainer!r}')
    return weight_dims, trainer, epoch, stamp


def sign_transitions(key, data, dims, stamp_ns=None):
    """Return the layout ``dims`` of a transition batch with its auth dim appended."""
    stamp_ns = _now_ns(stamp_ns)
    digest = _mac(key, TRANSITION_DOMAIN, f'{stamp_ns}\0', data, dims)
    return list(dims) + [(f'{TRANSITION_SCHEME};time={stamp_ns};mac={digest}', 0,
                          int(np.asarray(data).size))]


def split_transition_auth(dims):
    """Return (batch dims, (time ns, mac) or None) of a transition layout; AuthError if bad."""
    dims, match = _split_label(dims, _TLABEL, f'{TRANSITION_SCHEME};time=..;mac=..')
    if match is None:
        return dims, None
    return dims, (int(match.group(1)), match.group(2))


def verify_transitions(key, data, dims):
    """
    Return (batch dims, time ns) of a signed transition batch; AuthError if it is not.

    The MAC covers the time, the layout (with the source label) and the rows.
    """
    batch_dims, auth = split_transition_auth(dims)
    if auth is None:
        raise AuthError('unsigned transition batch (no auth dim)')
    stamp, digest = auth
    try:
        size_ok = int(dims[-1][2]) == int(np.asarray(data).size)
    except (TypeError, ValueError):
        size_ok = False
    if not size_ok:
        raise AuthError('auth dim does not match the batch size')
    try:
        want = _mac(key, TRANSITION_DOMAIN, f'{stamp}\0', data, batch_dims)
    except (TypeError, ValueError) as exc:
        raise AuthError(f'unreadable transition layout: {exc}') from None
    if not hmac.compare_digest(want, digest):
        raise AuthError('bad MAC (wrong key, or batch altered)')
    return batch_dims, stamp


def check_age(stamp_ns, now_ns, max_age_s):
    """Return None if ``stamp_ns`` is within ``max_age_s`` of ``now_ns``, else the reason."""
    age = (int(now_ns) - int(stamp_ns)) / 1e9
    if abs(age) <= float(max_age_s):
        return None
    return (f'signed {age:.1f} s ' + ('ago' if age > 0 else 'in the future')
            + f' (more than {float(max_age_s):g} s from this clock)')


def _transform(weights):
    """Return a name for the input transform of weights: none, clip or tanh."""
    if weights.feature_clip is None:
        return 'none'
    return weights.feature_squash or 'clip'


@dataclass
class Verdict:
    """Outcome of :meth:`WeightGate.check`: weights (None if refused), reason, counter key."""

    weights: object
    reason: str
    kind: str


class WeightGate:
    """
    The controller's decision on a weight message (see the module docstring).

    Parameters
    ----------
    reference : ActorWeights
        The controller's own configured actors: the joint count (the arm's: one actor per
        joint), the network shape and input transform (none, clip or tanh:
        :func:`.compensator.normalise_features`) candidates must have, and the a_max bound
        they must not exceed.
    key : bytes or None
        The shared key; None: no key configured.
    allow_unsigned : bool
        Without a key, take unsigned weights (versions then only increase).  Default False:
        without a key nothing is taken.
    trainer_id : str
        If set, only this trainer's weights are taken.
    max_change : float
        Largest RMS difference (per joint, normalised action) of the candidate's actions
        from the running actor's on the recent states; inf: no check.
    max_parameter : float
        Largest |parameter| accepted.
    max_age : float
        Largest |controller's clock - signing time| (s) of signed weights taken; inf: no
        check (unsigned weights carry no time).

    """

    def __init__(self, reference, key=None, allow_unsigned=False, trainer_id='',
                 max_change=MAX_CHANGE, max_parameter=MAX_PARAMETER, max_age=MAX_AGE_S):
        self.reference = reference
        self.n_joints = reference.n_joints
        self.layout = ActorWeights.expected_layout(reference.obs_dim, *reference.hidden,
                                                   reference.act_dim,
                                                   reference.feature_clip is not None,
                                                   reference.feature_squash, self.n_joints,
                                                   reference.has_prior)
        self.size = self.layout[-1][1] + self.layout[-1][2]
        self.a_max = np.asarray(reference.a_max, dtype=np.float64)
        self.key = key
        self.allow_unsigned = bool(allow_unsigned)
        self.trainer_id = str(trainer_id or '')
        self.max_change = float(max_change)
        self.max_parameter = float(max_parameter)
        self.max_age = float(max_age)
        self.last = None  # (epoch, version) of the last accepted weights
        self.trainer = None
        self.ready = False
        self.counts = {}

    def _refuse(self, kind, reason):
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return Verdict(None, reason, kind)

    def check(self, data, dims, recent=None, running=None, u_star=None, now_ns=None):
        """
        Return a :class:`Verdict` on (data, dims) of a weight message.

        ``recent`` are the raw features (m, n obs_dim) of the last states the controller saw
        (n joints), ``running`` the :class:`ActorWeights` in use (the reference of the action
        check; it applies once ``ready``, i.e. after the first accepted weights), ``u_star``
        (m, n) the
        hindsight needed compensation of those states (normalised), if known; ``now_ns`` the
        controller's clock (ns since 1970; default: now), against which the signing time is
        checked.
        """
        try:
            data = np.asarray(data, dtype=np.float64).ravel()
            dims = [(str(a), int(b), int(c)) for a, b, c in dims]
        except (TypeError, ValueError) as exc:
            return self._refuse('malformed', f'malformed weight message: {exc}')
        kind = _prior_kind(data)
        if kind is not None and kind != _prior_kind_of(self.reference):
            return self._refuse('shape', f"a {kind} actor for this controller's "
                                f'{_prior_kind_of(self.reference)} one (an actor with the '
                                'expert prior is never swapped for one without, nor back)')
        if data.size != self.size:
            joints = _header_joints(data)
            if joints is not None and joints != self.n_joints:
                return self._refuse('joints', f'weights for {joints} joints, this arm has '
                                    f'{self.n_joints}')
            return self._refuse('shape', f'{data.size} values, the network of this controller '
                                f'{self.reference.obs_dim}-{self.reference.hidden[0]}-'
                                f'{self.reference.hidden[1]}-{self.reference.act_dim} needs '
                                f'{self.size}')
        try:
            weight_dims, auth = split_auth(dims)
            if self.key is not None:
                weight_dims, trainer, epoch, stamp = verify(self.key, data, dims)
            elif not self.allow_unsigned:
                return self._refuse('no_key', 'no weights key configured and unsigned '
                                    'weights not allowed')
            elif auth is not None:
                return self._refuse('no_key', 'signed weights but no key to check them')
            else:
                trainer, epoch, stamp = None, None, None
        except AuthError as exc:
            kind = 'unsigned' if 'unsigned' in str(exc) else 'bad_mac'
            return self._refuse(kind, str(exc))
        if self.trainer_id and trainer != self.trainer_id:
            return self._refuse('trainer', f'weights from trainer {trainer!r}, expected '
                                f'{self.trainer_id!r}')
        try:
            weights = ActorWeights.from_flat(data, weight_dims, OBS_DIM,
                                             n_joints=self.n_joints)
        except WeightError as exc:
            return self._refuse('invalid', str(exc))
        order = (-1 if epoch is None else epoch, weights.version)
        if self.last is not None:
            if order == self.last:
                return self._refuse('duplicate', f'version {weights.version} already in use')
            if epoch is None or order[0] == self.last[0]:
                if weights.version < self.last[1]:
                    return self._refuse('stale', f'version {weights.version} older than '
                                        f'{self.last[1]} of the same trainer run')
            elif order[0] < self.last[0]:
                return self._refuse('stale', f'epoch {epoch} older than {self.last[0]}')
        if epoch is not None and math.isfinite(self.max_age):
            late = check_age(stamp, _now_ns(now_ns), self.max_age)
            if late:
                return self._refuse('expired', f'weights of trainer {trainer!r} (epoch {epoch}) '
                                    + late)
        if weights.hidden != self.reference.hidden or weights.obs_dim != self.reference.obs_dim:
            return self._refuse('shape', f'network {weights.hidden} != {self.reference.hidden}')
        ref = self.reference
        if ((weights.feature_clip is None) != (ref.feature_clip is None)
                or weights.feature_squash != ref.feature_squash):
            return self._refuse('shape', f'input transform {_transform(weights)} != this '
                                f"controller's {_transform(ref)} (the actor was trained on "
                                'other inputs)')
        if ref.prior is not None and not np.array_equal(weights.prior, ref.prior):
            return self._refuse('shape', 'expert prior (kv, lambda_small, lambda_large, '
                                f"e_corner, on) {weights.prior.tolist()} != this controller's "
                                f'{ref.prior.tolist()}')
        if np.any(weights.a_max > self.a_max * (1.0 + 1e-12)):
            return self._refuse('a_max', f'a_max {weights.a_max.tolist()} N m exceeds this '
                                f'controller limit {self.a_max.tolist()}')
        biggest = max(float(np.max(np.abs(a))) for joint in weights.layers for wb in joint
                      for a in wb)
        if biggest > self.max_parameter:
            return self._refuse('parameter', f'|parameter| {biggest:.3g} > '
                                f'{self.max_parameter:g}')
        verdict = self._action_check(weights, recent, running, u_star)
        if verdict is not None:
            return verdict
        self.last = order
        self.trainer = trainer
        self.ready = True
        return Verdict(weights, f'accepted version {weights.version}'
                       + ('' if epoch is None else f' (trainer {trainer}, epoch {epoch})'),
                       'accepted')

    def _action_check(self, weights, recent, running, u_star=None):
        """Refuse non-finite actions, or actions far from the running actor's and from u*."""
        if recent is None or len(recent) == 0:
            return None
        n = self.n_joints
        recent = np.asarray(recent, dtype=np.float64).reshape(-1, n * OBS_DIM)
        with np.errstate(all='ignore'):
            u = NumpyActors(weights).forward(recent)
        if not np.all(np.isfinite(u)):
            return self._refuse('actions', 'non-finite actions on the recent states')
        if not self.ready or running is None or not np.isfinite(self.max_change):
            return None
        with np.errstate(all='ignore'):
            u_run = NumpyActors(running).forward(recent)
        rms = np.sqrt(np.mean((u - u_run) ** 2, axis=0))
        ok = rms <= self.max_change
        if np.all(ok):
            return None
        text = (f'actions differ from those of the running actor by RMS '
                f'{np.round(rms, 3).tolist()} (limit {self.max_change:g}) on the last '
                f'{recent.shape[0]} states')
        if u_star is not None and len(u_star) == len(recent):
            u_star = np.asarray(u_star, dtype=np.float64).reshape(-1, n)
            err = np.sqrt(np.mean((u - u_star) ** 2, axis=0))
            err_run = np.sqrt(np.mean((u_run - u_star) ** 2, axis=0))
            ok |= err <= err_run + U_STAR_SLACK  # per joint: a large change that improves
            if np.all(ok):
                return None
            text += (f', and track u* worse (RMS {np.round(err, 3).tolist()} vs '
                     f'{np.round(err_run, 3).tolist()})')
        return self._refuse('actions', text)


def _prior_kind(data):
    """Return 'prior' or 'plain' by a weight vector's header format (None: no header)."""
    if data.size < 8 or data[0] != FORMAT_MAGIC:
        return None
    return 'prior' if data[1] == FORMAT_VERSION_PRIOR else 'plain'


def _prior_kind_of(weights):
    """Return 'prior' or 'plain' of :class:`ActorWeights`."""
    return 'prior' if weights.has_prior else 'plain'


def _header_joints(data):
    """Return the joint count a weight vector's header states (None: no readable header)."""
    if data.size < 8 or data[0] != FORMAT_MAGIC:
        return None
    n = data[3]
    return int(n) if np.isfinite(n) and n == int(n) and 0 < n <= 1000 else None
