"""
The learned compensator on the control tick: state Gamma, numpy actors, weight messages.

DDPG-NNFTSMC (section 3.2) adds a learned torque a (N m) to the NNFTSMC law (eq. 12)::

    tau = tau_NNFTSMC + a,   a_j = a_max_j tanh(mu_j(Gamma_j)),   j = 1 ... n

with one actor mu_j per joint (trained by :mod:`.agent`).  This module holds everything the tick
needs, with numpy only (no torch, no rclpy):

- the time-delay estimate of the lumped uncertainty D of eq. 2-3 from measured signals,
  :func:`tde_estimate`;
- the per-joint state Gamma_j (:data:`FEATURE_NAMES`), :func:`features`;
- the needed compensation a* that the reward and the warm start compare the action with,
  :func:`needed_compensation` (uncertainty cancellation plus reaching effort);
- :class:`ActorWeights`: the actors (one per joint) with their input scales and bounds,
  (de)serialised to a flat float64 vector with a self-describing layout
  (std_msgs/Float64MultiArray), validated;
- :class:`Compensator`: the callable the law queries every tick (p99 well under 30 us);
- checkpoints (.npz) and an inference benchmark.

Flat weight layout (format 1), ``data`` is float64 and ``dims`` lists one block per entry as
(label, size, stride) where ``stride`` is the block's start offset in ``data``::

    header           8   [magic 4685, format 1, weights version, n_joints 2, obs_dim,
                          hidden1, hidden2, act_dim]
    j{j}/feature_scale  obs_dim     Gamma_j = raw features / feature_scale
    j{j}/feature_clip   obs_dim     format 2 only: Gamma_j clipped to [-clip, clip] (inf: none)
    j{j}/feature_tanh   obs_dim     format 3 only: Gamma_j = c tanh((raw / scale) / c) (inf: none)
    j{j}/a_max          1           bound of a_j, N m
    j{j}/l1/weight      hidden1 x obs_dim (row-major, torch's (out, in))
    j{j}/l1/bias        hidden1
    j{j}/l2/weight      hidden2 x hidden1
    j{j}/l2/bias        hidden2
    j{j}/l3/weight      act_dim x hidden2
    j{j}/l3/bias        act_dim

for j = 0 ... n-1 in that order (n = n_joints of the header: 2 for the paper's arm).  Labels
are ``name:shape`` (e.g. ``j0/l1/weight:32x5``).  The actor is
relu(relu(x W1^T + b1) W2^T + b2) W3^T + b3, then tanh, times a_max.  Weights without a
feature clip (the default, the shipped checkpoint) are written in format 1, without the
``feature_clip`` blocks; weights with one in format 2, weights with the saturating rescale
(``feature_squash='tanh'``) in format 3 with ``feature_tanh`` blocks in the same place
(:func:`normalise_features`).

Weights with the expert prior (:data:`PRIOR_FIELDS`, residual policy learning: the actor is
a_j = a_max_j tanh(a*_j / a_max_j + mu_j(Gamma_j)), a* the needed compensation) are written in
format 4: the blocks of format 1, then one ``j{j}/prior:5`` block per joint (kv N m s/rad,
lambda_small 1/s, lambda_large 1/s, e_corner rad, on 1/0) after all the joints' blocks.  A
prior reads the raw e1, e2, d_hat, so format 4 has no feature clip.
"""

from dataclasses import dataclass
import json
import math
import os
import re
import time
import zipfile
import zlib

import numpy as np

from ..arm.dynamics import SCALAR_OPS
from ..files import open_regular
from ..package_files import find_shipped_file

#: Names of the per-joint state Gamma_j, in order (each divided by its feature scale).
FEATURE_NAMES = ('e1', 'e2', 's', 'd_hat', 'a_prev')
#: Raw units of the features: rad, rad/s, (s of eq. 11), N m, normalised action.
FEATURE_UNITS = ('rad', 'rad/s', 'rad', 'N m', '1')
OBS_DIM = len(FEATURE_NAMES)
#: First header entry of a weight vector (the paper's article number).
FORMAT_MAGIC = 4685.0
#: Version of the flat layout documented in the module docstring (no feature clip).
FORMAT_VERSION = 1
#: Version of the layout with ``j{j}/feature_clip`` blocks (weights with a feature clip).
FORMAT_VERSION_CLIP = 2
#: Version of the layout with ``j{j}/feature_tanh`` blocks (the saturating rescale).
FORMAT_VERSION_TANH = 3
#: Transforms of a bounded feature (``feature_squash``): None the hard clip, 'tanh' the
#: saturating rescale c tanh(x / c); with the format and the block label each is shipped in.
SQUASH_FORMATS = {None: (FORMAT_VERSION_CLIP, 'feature_clip'),
                  'tanh': (FORMAT_VERSION_TANH, 'feature_tanh')}
#: Version of the layout with ``j{j}/prior`` blocks (actors with the expert prior).
FORMAT_VERSION_PRIOR = 4
#: Entries of a joint's expert prior (``j{j}/prior``): the needed compensation's constants
#: (:func:`needed_compensation`) and whether the prior is on (1) or off (0).
PRIOR_FIELDS = ('kv', 'lambda_small', 'lambda_large', 'e_corner', 'on')
HEADER_LABELS = ('magic', 'format_version', 'weights_version', 'n_joints', 'obs_dim',
                 'hidden1', 'hidden2', 'act_dim')
N_JOINTS = 2


class WeightError(ValueError):
    """A weight vector or checkpoint that cannot be used; the message says why."""


@dataclass(frozen=True)
class CompensatorDesign:
    """
    Feature scales, action bounds and the needed compensation (see ``doc/ddpg.md``).

    Attributes
    ----------
    feature_scale : tuple
        Divisors of the raw features (:data:`FEATURE_NAMES`): rad, rad/s, rad, N m, 1; one
        row for every joint, or one row per joint (a URDF arm's checkpoint: d_hat's scale is
        a_max_j / 8), :func:`joint_scales`.
    a_max : tuple
        Bound of the compensation torque per joint, N m (a = a_max tanh(.)).
    kv : tuple
        Velocity-error gain of the needed compensation per joint, N m s/rad.
    lambda_small, lambda_large : float
        Slopes of the reaching velocity reference near zero error and far from it, 1/s.
        ``lambda_small`` may instead be a tuple of one slope per joint (a URDF arm whose
        saturated wrist limit-cycles under the stiff reference of the others,
        doc/n_joints_training.md "Per-joint reaching slope"); arrays of errors (..., n)
        then take joint j's slope in column j (:func:`reaching_velocity`).
    e_corner : float
        Position error where the reference slope turns from ``lambda_small`` to
        ``lambda_large``, rad.
    feature_clip : tuple or None
        Bound of each normalised feature (after the division by ``feature_scale``, one value
        per :data:`FEATURE_NAMES`, inf: that feature unclipped): Gamma_j is clipped to
        [-clip, clip] (:func:`normalise_features`) in training and on the tick.  None (the
        default, the shipped checkpoint): no clip.
    feature_squash : str or None
        How a feature is held inside its bound c = ``feature_clip``: None (or 'clip', stored
        as None) the hard clip, 'tanh' the saturating rescale Gamma = c tanh((raw / scale) /
        c), which is the identity near 0 and keeps a (shrinking) slope up to the bound.
        'tanh' needs a ``feature_clip``.
    prior : bool
        The actors carry the expert prior (residual policy, :func:`prior_logit`): a_j = a_max_j
        tanh(a*_j / a_max_j + mu_j(Gamma_j)) with a* of this design's kv, lambdas, e_corner.
        Needs no ``feature_clip`` (the prior reads the raw e1, e2, d_hat).  False (the
        default, the paper arm's checkpoint): a_j = a_max_j tanh(mu_j(Gamma_j)).

    """

    feature_scale: tuple = (0.01, 0.5, 0.01, 50.0, 1.0)
    a_max: tuple = (400.0, 200.0)
    kv: tuple = (400.0, 200.0)
    lambda_small: float = 25.0
    lambda_large: float = 1.5
    e_corner: float = 0.01
    feature_clip: tuple = None
    feature_squash: str = None
    prior: bool = False

    def __post_init__(self):
        """Refuse a bad feature clip or squash, or a prior with a clip (checked once, here)."""
        object.__setattr__(self, 'feature_scale', _scale_tuple(self.feature_scale))
        if self.feature_clip is not None:
            object.__setattr__(self, 'feature_clip',
                               tuple(float(c) for c in check_feature_clip(self.feature_clip)))
        object.__setattr__(self, 'feature_squash', check_feature_squash(self.feature_squash,
                                                                        self.feature_clip))
        object.__setattr__(self, 'prior', bool(self.prior))
        if not np.isscalar(self.lambda_small):
            object.__setattr__(self, 'lambda_small',
                               tuple(float(v) for v in np.ravel(self.lambda_small)))
        if self.prior and self.feature_clip is not None:
            raise ValueError(PRIOR_CLIP_ERROR)

    def to_dict(self):
        """Return the design as a JSON-friendly dict."""
        return {'feature_scale': np.asarray(self.feature_scale).tolist(),
                'a_max': list(self.a_max),
                'kv': list(self.kv), 'lambda_small': (list(self.lambda_small) if isinstance(
                    self.lambda_small, tuple) else self.lambda_small),
                'lambda_large': self.lambda_large, 'e_corner': self.e_corner,
                'feature_clip': None if self.feature_clip is None else
                [_json_float(c) for c in self.feature_clip],
                'feature_squash': self.feature_squash} | ({'prior': True} if self.prior else {})

    @classmethod
    def from_dict(cls, data):
        """Rebuild a design from :meth:`to_dict` output (older dicts: no clip, squash, prior)."""
        clip = data.get('feature_clip')
        return cls(tuple(data['feature_scale']), tuple(data['a_max']), tuple(data['kv']),
                   _slope(data['lambda_small']), float(data['lambda_large']),
                   float(data['e_corner']),
                   None if clip is None else tuple(float(c) for c in clip),
                   data.get('feature_squash'), bool(data.get('prior', False)))


def _slope(value):
    """Return a stored lambda_small: one float, or a tuple of one per joint (1/s)."""
    return float(value) if np.isscalar(value) else tuple(float(v) for v in value)


def _scale_tuple(scale):
    """Return a feature scale as a tuple of floats, or a tuple of per-joint tuples."""
    if len(scale) and np.ndim(scale[0]) > 0:
        return tuple(tuple(float(v) for v in row) for row in scale)
    return tuple(float(v) for v in scale)


def joint_scales(feature_scale, n):
    """
    Return the feature scales of n joints as an (n, obs_dim) float64 array.

    ``feature_scale``: one row for every joint (obs_dim,) or one row per joint (n, obs_dim)
    (:attr:`CompensatorDesign.feature_scale`, :attr:`ActorWeights.feature_scale`); any other
    shape is a ValueError.
    """
    scale = np.asarray(feature_scale, dtype=np.float64)
    if scale.ndim not in (1, 2) or (scale.ndim == 2 and scale.shape[0] != int(n)):
        raise ValueError(f'feature scale of shape {scale.shape} is not one row or {n} rows')
    return np.array(np.broadcast_to(scale, (int(n), scale.shape[-1])))


#: Why a prior and a feature clip do not go together (one line, ValueError / WeightError).
PRIOR_CLIP_ERROR = ('the expert prior reads the raw e1, e2, d_hat: it takes no feature clip '
                    '(drop --feature-clip, or train without --prior)')


def _json_float(value):
    """Return a float for JSON; inf as the string 'inf' (JSON has no infinity)."""
    return 'inf' if math.isinf(value) else float(value)


def check_feature_clip(clip, n=OBS_DIM, name='feature_clip'):
    """
    Return a feature clip as a float array of n bounds, or raise ValueError saying why.

    ``clip`` is one bound (all features) or n bounds (one per :data:`FEATURE_NAMES`), in
    normalised units (Gamma = raw / feature_scale); each must be > 0 and not NaN; inf leaves
    that feature unclipped.
    """
    try:
        c = np.atleast_1d(np.asarray(clip, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be numbers, got {clip!r}') from exc
    if c.ndim != 1 or c.size not in (1, n):
        raise ValueError(f'{name} needs 1 or {n} bounds ({", ".join(FEATURE_NAMES)}), got '
                         f'{c.size}')
    if np.any(np.isnan(c)) or np.any(c <= 0.0):
        raise ValueError(f'{name} bounds must be > 0 (inf: no clip), got {c.tolist()}')
    return np.broadcast_to(c, (n,)).copy()


def check_feature_squash(squash, clip=None, name='feature_squash'):
    """
    Return a feature squash as None (the hard clip) or 'tanh', or raise ValueError saying why.

    'clip' and None both mean the hard clip; 'tanh' (the saturating rescale of
    :func:`normalise_features`) needs a bound, ``clip`` not None.
    """
    if squash in (None, 'clip'):
        return None
    if squash not in SQUASH_FORMATS:
        raise ValueError(f'{name} must be clip or tanh, got {squash!r}')
    if clip is None:
        raise ValueError(f'{name} {squash} needs a bound (feature_clip / --feature-clip)')
    return squash


def normalise_features(raw, scale, clip=None, squash=None):
    """
    Return Gamma = raw / scale, held inside [-clip, clip] per feature if ``clip`` is given.

    The one transform from raw features (:data:`FEATURE_NAMES`, units :data:`FEATURE_UNITS`,
    last axis) to the actor's input, used by training (:func:`features`, the replay rows) and
    by the tick (:class:`NumpyActors`).  ``scale`` and ``clip`` broadcast against the last
    axis; ``clip`` None: no bound (the default design).  ``squash`` None: the hard clip,
    Gamma = clip(x, -c, c) with x = raw / scale and c = clip; 'tanh': the saturating rescale
    Gamma = c tanh(x / c) (slope 1 at 0, |Gamma| < c).  A bound of inf leaves that feature
    unchanged in both.
    """
    x = np.asarray(raw) / scale
    if clip is None:
        return x
    c = np.asarray(clip)
    if squash is None:
        return np.clip(x, -c, c)
    if squash != 'tanh':
        raise ValueError(f'feature squash must be None or tanh, got {squash!r}')
    finite = np.isfinite(c)
    if np.all(finite):
        return c * np.tanh(x / c)
    cf = np.where(finite, c, 1.0)
    return np.where(finite, cf * np.tanh(x / cf), x)


def tde_estimate(nominal, q2p, dq1p, dq2p, dq1, dq2, tau1p, tau2p, dt, ops=SCALAR_OPS):
    """
    Return the time-delay estimate (d1, d2) of the lumped uncertainty D over the last tick, N m.

    From eq. 2, D = tau - M~(q) ddq - C~(q, dq) dq.  Over the last tick [t-1, t] the torque
    tau_prev was held, and ddq is estimated by (dq_t - dq_t-1) / dt, so::

        D_t-1 = tau_prev - M~(q_t-1) (dq_t - dq_t-1) / dt - C~(q_t-1, dq_t-1) dq_t-1

    ``q2p, dq1p, dq2p`` are q2 (rad) and dq (rad/s) of the previous tick, ``dq1, dq2`` of this
    tick.  Works on floats (``SCALAR_OPS``) and on arrays (``ARRAY_OPS``, many arms).
    """
    m11, m12, m22, cd1, cd2 = nominal.terms(q2p, dq1p, dq2p, ops)
    a1 = (dq1 - dq1p) / dt
    a2 = (dq2 - dq2p) / dt
    return tau1p - m11 * a1 - m12 * a2 - cd1, tau2p - m12 * a1 - m22 * a2 - cd2


def tde_estimate_joints(nominal, q_prev, dq_prev, dq, tau_prev, dt):
    """
    Return the time-delay estimate of D over the last tick for n joints (a tuple, N m).

    D_t-1 = tau_prev - M~(q_t-1) (dq_t - dq_t-1) / dt - bias~(q_t-1, dq_t-1) (eq. 2), with
    ``q_prev``, ``dq_prev`` of the previous tick (rad, rad/s), ``dq`` of this one and
    ``tau_prev`` the torque held over the tick.  ``nominal`` with ``terms`` (the paper arm's
    closed form) is :func:`tde_estimate`, the fast path; otherwise a RobotModel's
    ``mass_matrix`` and ``bias``.
    """
    if getattr(nominal, 'terms', None) is not None:
        return tde_estimate(nominal, q_prev[1], dq_prev[0], dq_prev[1], dq[0], dq[1],
                            tau_prev[0], tau_prev[1], dt)
    mass, bias = nominal.mass_and_bias(q_prev, dq_prev)
    acc = [(a - b) / dt for a, b in zip(dq, dq_prev)]  # floats: numpy's values, fewer calls
    return tuple([t - m - b for t, m, b in zip(tau_prev, mass.dot(acc).tolist(),
                                               bias.tolist())])


def reaching_velocity(e1, design, ops=SCALAR_OPS):
    """
    Return the velocity-error reference e2_ref(e1) of the reaching effort, rad/s.

    e2_ref = -(lambda_large e1 + (lambda_small - lambda_large) e_c tanh(e1 / e_c)): slope
    lambda_small near e1 = 0 (stiff tracking), lambda_large for |e1| >> e_c (a large initial
    error decays gently instead of in a velocity burst).  A per-joint lambda_small (a tuple)
    is taken as an array over the last axis of ``e1`` (..., n).
    """
    ec = design.e_corner
    small = design.lambda_small
    if isinstance(small, tuple):
        small = np.asarray(small)
    return -(design.lambda_large * e1
             + (small - design.lambda_large) * ec * ops.tanh(e1 / ec))


def needed_compensation(d, e1, e2, kv, design, ops=SCALAR_OPS):
    """
    Return the needed compensation a* = D - kv (e2 - e2_ref(e1)) of one joint, N m.

    ``d`` is the lumped uncertainty D of eq. 2-3 (N m), ``e1``, ``e2`` the joint's errors
    (eq. 4-5), ``kv`` its gain (N m s/rad).  The first part cancels D (what the paper's DDPG
    learns); the second supplies the reaching effort that the corrected eq. 12 lacks when
    sig(e2)^(2-eta) brakes e2 to ~0 off the surface (see ``doc/ddpg.md``).
    """
    return d - kv * (e2 - reaching_velocity(e1, design, ops))


def prior_rows(design, n):
    """
    Return the expert prior of a design for n joints, shape (n, 5) (:data:`PRIOR_FIELDS`).

    Row j: kv_j (N m s/rad; one for all joints or one per joint), lambda_small (1/s; one for
    all joints or one per joint), lambda_large (1/s), e_corner (rad), on = 1.
    """
    rows = np.empty((n, len(PRIOR_FIELDS)))
    for k, value in enumerate((design.kv, design.lambda_small)):
        rows[:, k] = np.broadcast_to(np.asarray(value, dtype=np.float64).ravel(), (n,))
    rows[:, 2:] = (design.lambda_large, design.e_corner, 1.0)
    return rows


class PriorConstants:
    """The reaching reference's constants of prior rows, as :func:`reaching_velocity` reads."""

    def __init__(self, lambda_small, lambda_large, e_corner):
        self.lambda_small, self.lambda_large, self.e_corner = (
            lambda_small, lambda_large, e_corner)


def prior_logit(e1, e2, d_hat, kv, constants, a_max, ops=SCALAR_OPS):
    """
    Return the expert prior's pre-activation z_prior = a* / a_max (dimensionless).

    a* = D - kv (e2 - e2_ref(e1)) is :func:`needed_compensation` with d = d_hat (N m, eq. 2-3),
    e1 (rad), e2 (rad/s), kv (N m s/rad) and ``constants`` (lambda_small, lambda_large,
    e_corner: a :class:`PriorConstants` or a design); a_max in N m.  The actor with the prior
    is a = a_max tanh(z_prior + mu(Gamma)): at mu = 0 it is the law tde_nnftsmc's compensation
    a_max tanh(a* / a_max).  Floats, numpy arrays (``ARRAY_OPS``) or torch tensors (ops with
    torch's tanh).
    """
    return needed_compensation(d_hat, e1, e2, kv, constants, ops) / a_max


def features(e1, e2, s, d_hat, a_prev, scale, clip=None, squash=None):
    """
    Return Gamma_j, the normalised per-joint state, stacked on a new last axis.

    Inputs are floats or arrays of one shape: position error e1 (rad), velocity error e2
    (rad/s), sliding variable s (eq. 11), estimated uncertainty d_hat (N m, eq. 2-3), previous
    normalised action a_prev; ``scale`` has one divisor per feature (:data:`FEATURE_NAMES`),
    ``clip`` one bound per feature or None, ``squash`` how it bounds
    (:func:`normalise_features`).
    """
    raw = np.stack([np.asarray(e1), np.asarray(e2), np.asarray(s), np.asarray(d_hat),
                    np.asarray(a_prev)], axis=-1)
    return normalise_features(raw, np.asarray(scale), clip, squash)


def _label(name, shape):
    return name + ':' + 'x'.join(str(int(n)) for n in shape)


class ActorWeights:
    """
    Both joints' actors as float64 arrays, with their input scales, bounds and version.

    Parameters
    ----------
    layers : list
        Per joint, a list of three (weight (out, in), bias (out,)) pairs.
    feature_scale : array_like
        Shape (2, obs_dim): Gamma_j = raw features / feature_scale[j].
    a_max : array_like
        Shape (2,): bound of each joint's compensation torque, N m.
    version : int
        Monotone counter of the weights (0 for a fresh actor).
    feature_clip : array_like or None
        Shape (2, obs_dim): bound of each normalised feature, Gamma_j clipped to
        [-feature_clip[j], feature_clip[j]] (inf: unclipped; :func:`normalise_features`).
        None: no clip (format 1 of the flat layout).
    feature_squash : str or None
        None: the hard clip (format 2); 'tanh': the saturating rescale inside the same bounds
        (format 3; :func:`normalise_features`).  'tanh' needs a ``feature_clip``.
    prior : array_like or None
        Shape (n, 5): each joint's expert prior (:data:`PRIOR_FIELDS`: kv, lambda_small,
        lambda_large, e_corner, on), the actor then a_j = a_max_j tanh(z_prior_j + mu_j) with
        z_prior = a* / a_max (:func:`prior_logit`) on the joints whose ``on`` is 1 (format 4).
        None: no prior (formats 1-3).  A prior takes no ``feature_clip``.

    """

    def __init__(self, layers, feature_scale, a_max, version=0, feature_clip=None,
                 feature_squash=None, prior=None):
        self.layers = [[(np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64))
                        for w, b in joint] for joint in layers]
        n = self.n_joints
        if n < 1:
            raise WeightError('expected one actor per joint, got none')
        try:
            self.feature_scale = np.asarray(feature_scale, dtype=np.float64).reshape(n, -1)
            self.a_max = np.asarray(a_max, dtype=np.float64).reshape(n)
            self.feature_clip = (None if feature_clip is None else
                                 np.asarray(feature_clip, dtype=np.float64).reshape(n, -1))
            self.prior = (None if prior is None else
                          np.asarray(prior, dtype=np.float64).reshape(n, len(PRIOR_FIELDS)))
        except ValueError as exc:
            raise WeightError(f'{n} actors: feature scales, bounds or clips do not fit: '
                              f'{exc}') from exc
        self.version = int(version)
        try:
            self.feature_squash = check_feature_squash(feature_squash, self.feature_clip)
        except ValueError as exc:
            raise WeightError(str(exc)) from exc
        self.validate()

    @property
    def n_joints(self):
        """Return the number of joints (one actor each)."""
        return len(self.layers)

    @property
    def obs_dim(self):
        """Size of Gamma_j."""
        return self.layers[0][0][0].shape[1]

    @property
    def hidden(self):
        """Hidden layer sizes (hidden1, hidden2)."""
        return self.layers[0][0][0].shape[0], self.layers[0][1][0].shape[0]

    @property
    def act_dim(self):
        """Size of each joint's action (1)."""
        return self.layers[0][2][0].shape[0]

    def validate(self, obs_dim=None):
        """Raise :class:`WeightError` unless shapes chain, values are finite and bounds > 0."""
        n = self.n_joints
        if obs_dim is not None and self.obs_dim != obs_dim:
            raise WeightError(f'actor input size {self.obs_dim} != expected {obs_dim} '
                              f'({", ".join(FEATURE_NAMES)})')
        ref = [(w.shape, b.shape) for w, b in self.layers[0]]
        for j, joint in enumerate(self.layers):
            if len(joint) != 3:
                raise WeightError(f'actor j{j}: expected 3 layers, got {len(joint)}')
            n_in = self.obs_dim
            for k, (w, b) in enumerate(joint):
                where = f'actor j{j} layer {k + 1}'
                if w.ndim != 2 or b.ndim != 1:
                    raise WeightError(f'{where}: weight must be 2-D and bias 1-D')
                if w.shape[1] != n_in or b.shape[0] != w.shape[0]:
                    raise WeightError(f'{where}: shapes {w.shape}, {b.shape} do not chain '
                                      f'from input size {n_in}')
                if (w.shape, b.shape) != ref[k]:
                    raise WeightError(f'{where}: shape differs from joint 0')
                if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                    raise WeightError(f'{where}: non-finite values')
                n_in = w.shape[0]
        if self.feature_scale.shape != (n, self.obs_dim):
            raise WeightError(f'feature_scale shape {self.feature_scale.shape} != '
                              f'{(n, self.obs_dim)}')
        if not (np.all(np.isfinite(self.feature_scale)) and np.all(self.feature_scale > 0)):
            raise WeightError('feature_scale must be finite and > 0')
        if not (np.all(np.isfinite(self.a_max)) and np.all(self.a_max > 0)):
            raise WeightError('a_max must be finite and > 0')
        if self.feature_clip is not None:
            if self.feature_clip.shape != (n, self.obs_dim):
                raise WeightError(f'feature_clip shape {self.feature_clip.shape} != '
                                  f'{(n, self.obs_dim)}')
            if np.any(np.isnan(self.feature_clip)) or np.any(self.feature_clip <= 0):
                raise WeightError('feature_clip must be > 0 (inf: no clip), not NaN')
        if self.prior is not None:
            self._validate_prior()
        if self.version < 0:
            raise WeightError(f'version must be >= 0, got {self.version}')

    def _validate_prior(self):
        """Raise :class:`WeightError` unless the prior is usable (finite, in range, no clip)."""
        p = self.prior
        if self.feature_clip is not None:
            raise WeightError(PRIOR_CLIP_ERROR)
        if not np.all(np.isfinite(p)):
            raise WeightError('prior: non-finite values')
        if np.any(p[:, :3] < 0.0) or np.any(p[:, 3] <= 0.0):
            raise WeightError('prior: kv, lambda_small, lambda_large must be >= 0 and '
                              'e_corner > 0')
        if not np.all((p[:, 4] == 0.0) | (p[:, 4] == 1.0)):
            raise WeightError(f'prior: on must be 0 or 1, got {p[:, 4].tolist()}')

    @property
    def has_prior(self):
        """Return whether the actors carry the expert prior (format 4)."""
        return self.prior is not None

    @classmethod
    def from_agents(cls, agents, feature_scale, a_max, version=0, feature_clip=None,
                    feature_squash=None, prior=None):
        """Copy the actors of :class:`~nnftsmc_ros.learning.agent.DDPGAgent` s (one per joint)."""
        return cls([agent.actor_arrays() for agent in agents], feature_scale, a_max, version,
                   feature_clip, feature_squash, prior)

    @classmethod
    def for_design(cls, layers, design, version=0):
        """
        Return weights of ``layers`` (one actor per joint) with a design's scales and bounds.

        The design's clip and squash hold for every joint; its feature scale and ``a_max``
        have one row / bound per joint (or one for all); a design with ``prior`` gives every
        joint its expert prior (:func:`prior_rows`).
        """
        n = len(layers)
        clip = None if design.feature_clip is None else [design.feature_clip] * n
        a_max = np.broadcast_to(np.asarray(design.a_max, dtype=np.float64).ravel(), (n,))
        return cls(layers, joint_scales(design.feature_scale, n), a_max, version, clip,
                   design.feature_squash, prior_rows(design, n) if design.prior else None)

    def with_layers(self, layers, version=None):
        """Return weights of ``layers`` with these weights' scales, bounds, clip, squash, prior."""
        return ActorWeights(layers, self.feature_scale, self.a_max,
                            self.version if version is None else version, self.feature_clip,
                            self.feature_squash, self.prior)

    def design_clip(self):
        """
        Return the feature clip as a design tuple (None: no clip).

        A :class:`CompensatorDesign` has one clip for both joints; weights whose joints are
        clipped differently have none (ValueError), rather than joint 0's standing for both.
        """
        if self.feature_clip is None:
            return None
        clip = tuple(self.feature_clip[0].tolist())
        if any(tuple(c.tolist()) != clip for c in self.feature_clip[1:]):
            raise ValueError('the joints have different feature clips: no single design clip')
        return clip

    @classmethod
    def random(cls, design=CompensatorDesign(), hidden=(32, 64), seed=0, version=0,
               n_joints=None):
        """
        Return untrained actors with torch's default init ranges (U(+-1/sqrt(fan_in))).

        ``n_joints``: one actor per joint (default: one per entry of the design's ``a_max``).
        """
        rng = np.random.default_rng(seed)
        layers = []
        for _ in range(len(design.a_max) if n_joints is None else int(n_joints)):
            joint, n_in = [], OBS_DIM
            for n_out in (hidden[0], hidden[1], 1):
                bound = 1.0 / math.sqrt(n_in)
                joint.append((rng.uniform(-bound, bound, (n_out, n_in)),
                              rng.uniform(-bound, bound, n_out)))
                n_in = n_out
            layers.append(joint)
        return cls.for_design(layers, design, version)

    def to_flat(self):
        """
        Return (data, dims): the flat float64 vector and its layout (module docstring).

        ``dims`` is a list of (label, size, stride) triples, one per block, ready for
        std_msgs/MultiArrayDimension; ``stride`` is the block's offset in ``data``.
        """
        h1, h2 = self.hidden
        clip = self.feature_clip is not None
        fmt, block = SQUASH_FORMATS[self.feature_squash] if clip else (FORMAT_VERSION, None)
        if self.prior is not None:
            fmt = FORMAT_VERSION_PRIOR
        blocks = [('header', np.array([FORMAT_MAGIC, fmt, self.version, self.n_joints,
                                       self.obs_dim, h1, h2, self.act_dim], dtype=np.float64))]
        for j, joint in enumerate(self.layers):
            blocks.append((f'j{j}/feature_scale', self.feature_scale[j]))
            if clip:
                blocks.append((f'j{j}/{block}', self.feature_clip[j]))
            blocks.append((f'j{j}/a_max', self.a_max[j:j + 1]))
            for k, (w, b) in enumerate(joint):
                blocks.append((f'j{j}/l{k + 1}/weight', w))
                blocks.append((f'j{j}/l{k + 1}/bias', b))
        if self.prior is not None:
            blocks += [(f'j{j}/prior', self.prior[j]) for j in range(self.n_joints)]
        data, dims, offset = [], [], 0
        for name, arr in blocks:
            dims.append((_label(name, arr.shape), int(arr.size), offset))
            data.append(arr.ravel())
            offset += arr.size
        return np.concatenate(data), dims

    @staticmethod
    def expected_layout(obs_dim, h1, h2, act_dim, clip=False, squash=None, n_joints=N_JOINTS,
                        prior=False):
        """
        Return the (label, size, stride) list of a vector with these sizes.

        ``clip`` False: format 1; True: format 2 (``squash`` None) or 3 (``squash`` 'tanh');
        ``prior`` True (no clip): format 4, format 1's blocks then ``j{j}/prior`` per joint;
        blocks for ``n_joints`` actors (j0 ... j{n-1}).
        """
        block = SQUASH_FORMATS[squash][1]
        shapes = [('header', (len(HEADER_LABELS),))]
        for j in range(n_joints):
            shapes += [(f'j{j}/feature_scale', (obs_dim,))]
            if clip:
                shapes += [(f'j{j}/{block}', (obs_dim,))]
            shapes += [(f'j{j}/a_max', (1,)),
                       (f'j{j}/l1/weight', (h1, obs_dim)), (f'j{j}/l1/bias', (h1,)),
                       (f'j{j}/l2/weight', (h2, h1)), (f'j{j}/l2/bias', (h2,)),
                       (f'j{j}/l3/weight', (act_dim, h2)), (f'j{j}/l3/bias', (act_dim,))]
        if prior:
            shapes += [(f'j{j}/prior', (len(PRIOR_FIELDS),)) for j in range(n_joints)]
        dims, offset = [], 0
        for name, shape in shapes:
            size = int(np.prod(shape))
            dims.append((_label(name, shape), size, offset))
            offset += size
        return dims

    @classmethod
    def from_flat(cls, data, dims=None, obs_dim=OBS_DIM, min_version=None, n_joints=N_JOINTS):
        """
        Rebuild and validate weights from (data, dims) made by :meth:`to_flat`.

        Raises :class:`WeightError` with the reason for: wrong type or size, a bad magic or
        format, a header that does not match ``obs_dim`` (default :data:`OBS_DIM`), labels,
        sizes or offsets that differ from the layout, non-finite values, a version below
        ``min_version`` or not a non-negative integer, a joint count other than ``n_joints``
        (None: any, the header's).  ``dims=None`` skips the label check.
        """
        try:
            data = np.asarray(data, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise WeightError(f'weights are not a float vector: {exc}') from exc
        if data.ndim != 1:
            raise WeightError(f'weights must be a 1-D vector, got shape {data.shape}')
        n_head = len(HEADER_LABELS)
        if data.size < n_head:
            raise WeightError(f'weights vector too short for its header ({data.size} < '
                              f'{n_head})')
        head = data[:n_head]
        if not np.all(np.isfinite(head)):
            raise WeightError('non-finite header')
        if head[0] != FORMAT_MAGIC:
            raise WeightError(f'bad magic {head[0]!r} (expected {FORMAT_MAGIC})')
        if head[1] not in (FORMAT_VERSION, FORMAT_VERSION_CLIP, FORMAT_VERSION_TANH,
                           FORMAT_VERSION_PRIOR):
            raise WeightError(f'unsupported format version {head[1]!r} (this reader: '
                              f'{FORMAT_VERSION}, {FORMAT_VERSION_CLIP}, '
                              f'{FORMAT_VERSION_TANH}, {FORMAT_VERSION_PRIOR})')
        prior = head[1] == FORMAT_VERSION_PRIOR
        clip = head[1] not in (FORMAT_VERSION, FORMAT_VERSION_PRIOR)
        squash = 'tanh' if head[1] == FORMAT_VERSION_TANH else None
        block = SQUASH_FORMATS[squash][1]
        version = head[2]
        if version < 0 or version != math.floor(version) or version > 2.0 ** 53:
            raise WeightError(f'weights version must be a non-negative integer, got {version!r}')
        if min_version is not None and version < min_version:
            raise WeightError(f'weights version {int(version)} is older than {int(min_version)}')
        sizes = head[3:]
        if np.any(sizes != np.floor(sizes)) or np.any(sizes < 1) or np.any(sizes > 4096):
            raise WeightError(f'bad sizes in header: {sizes.tolist()}')
        n_obs, h1, h2, n_act = (int(v) for v in sizes[1:])
        n_expected, n_joints = n_joints, int(sizes[0])
        if n_expected is not None and n_joints != n_expected:
            raise WeightError(f'expected {n_expected} joints, header says {n_joints}')
        if obs_dim is not None and n_obs != obs_dim:
            raise WeightError(f'actor input size {n_obs} != expected {obs_dim} '
                              f'({", ".join(FEATURE_NAMES)})')
        if n_act != 1:
            raise WeightError(f'expected 1 action per joint, header says {n_act}')
        layout = cls.expected_layout(n_obs, h1, h2, n_act, clip, squash, n_joints, prior)
        total = layout[-1][1] + layout[-1][2]
        if data.size != total:
            raise WeightError(f'weights vector has {data.size} values, its header implies '
                              f'{total}')
        if dims is not None:
            dims = [(str(lbl), int(size), int(stride)) for lbl, size, stride in dims]
            if len(dims) != len(layout):
                raise WeightError(f'layout has {len(dims)} dims, expected {len(layout)}')
            for got, want in zip(dims, layout):
                if got != want:
                    raise WeightError(f'layout dim {got} != expected {want}')
        finite = np.isfinite(data)
        if clip:  # inf is a valid clip bound (that feature unclipped), NaN is not
            for lbl, size, off in layout:
                if f'/{block}' in lbl:
                    finite[off:off + size] = ~np.isnan(data[off:off + size])
        if not np.all(finite):
            bad = int(np.flatnonzero(~finite)[0])
            name = [lbl for lbl, size, off in layout if off <= bad < off + size][0]
            raise WeightError(f'non-finite value at index {bad} ({name})')
        blocks = {}
        for lbl, size, off in layout:
            name, shape = lbl.split(':')
            blocks[name] = data[off:off + size].reshape(tuple(int(n) for n in shape.split('x')))
        layers = [[(blocks[f'j{j}/l{k}/weight'], blocks[f'j{j}/l{k}/bias']) for k in (1, 2, 3)]
                  for j in range(n_joints)]
        scale = [blocks[f'j{j}/feature_scale'] for j in range(n_joints)]
        a_max = [blocks[f'j{j}/a_max'][0] for j in range(n_joints)]
        fclip = [blocks[f'j{j}/{block}'] for j in range(n_joints)] if clip else None
        rows = [blocks[f'j{j}/prior'] for j in range(n_joints)] if prior else None
        weights = cls(layers, scale, a_max, int(version), fclip, squash, rows)
        weights.validate(obs_dim)
        return weights


def _folded_prior(prior, a_max, obs_dim=OBS_DIM):
    """
    Return (M (2n, n obs_dim), g (n,), n): z_prior = (M x)[:n] + g tanh((M x)[n:]).

    :func:`prior_logit` of raw features x (n joints of :data:`FEATURE_NAMES`) written out,
    a* / a_max = (d - kv e2 - kv lambda_l e1 - kv (lambda_s - lambda_l) e_c tanh(e1 / e_c))
    / a_max: the linear part and the tanh's argument as one matrix; a joint whose prior is
    off has zero rows and g = 0.
    """
    n = prior.shape[0]
    e1, e2, d = (FEATURE_NAMES.index(k) for k in ('e1', 'e2', 'd_hat'))
    fold = np.zeros((2 * n, n * obs_dim))
    gain = np.zeros(n)
    for j, (kv, ls, ll, ec, on) in enumerate(prior.tolist()):
        if on != 1.0:
            continue
        base = j * obs_dim
        fold[j, base + d] = 1.0 / a_max[j]
        fold[j, base + e2] = -kv / a_max[j]
        fold[j, base + e1] = -kv * ll / a_max[j]
        fold[n + j, base + e1] = 1.0 / ec
        gain[j] = -kv * (ls - ll) * ec / a_max[j]
    return fold, gain, n


#: From this many joints on, :class:`NumpyActors` evaluates the hidden layer as stacked
#: per-joint blocks instead of one block-diagonal matrix (measured, see there).
STACKED_HIDDEN_JOINTS = 3


class NumpyActors:
    """
    The n actors evaluated at once: block-diagonal matrices (three mat-vec products).

    The hidden layer is n stacked blocks from :data:`STACKED_HIDDEN_JOINTS` joints on.

    ``forward(x)`` takes the raw features of both joints concatenated, shape (2 obs_dim,) or
    (n, 2 obs_dim), divides by the feature scales (and bounds them, if the weights have a
    feature clip, hard or tanh: :func:`normalise_features`) and returns tanh outputs in
    [-1, 1], shape (2,) or (n, 2).  Multiply by ``a_max`` for N m.
    """

    def __init__(self, weights):
        self.weights = weights
        self.n = weights.n_joints
        self.inv_scale = (1.0 / weights.feature_scale).ravel()
        self.scale = weights.feature_scale.ravel().copy()
        self.clip = None if weights.feature_clip is None else weights.feature_clip.ravel().copy()
        self.squash = weights.feature_squash
        self.a_max = weights.a_max.copy()
        self._prior = None
        self._kernel_arrays = None
        if weights.prior is not None:
            self._prior = _folded_prior(weights.prior, self.a_max, weights.obs_dim)
        self.W, self.b = [], []
        for k in range(3):
            ws = [joint[k][0] for joint in weights.layers]
            bs = [joint[k][1] for joint in weights.layers]
            rows, cols = sum(w.shape[0] for w in ws), sum(w.shape[1] for w in ws)
            big = np.zeros((rows, cols))
            r = c = 0
            for w in ws:
                big[r:r + w.shape[0], c:c + w.shape[1]] = w
                r, c = r + w.shape[0], c + w.shape[1]
            self.W.append(big)
            self.b.append(np.concatenate(bs))
        if self.clip is None:
            # Fold the feature scales into the first layer: W1 (x / scale) = (W1 / scale) x.
            self.W[0] = self.W[0] * self.inv_scale
        self.WT = [w.T.copy() for w in self.W]
        self._h = [np.empty(w.shape[0]) for w in self.W]
        # The hidden layer as n stacked (hidden2, hidden1) blocks for n >= 3: the block-
        # diagonal product does n^2 blocks of work for n blocks of use (Panda: 23 vs 13 us per
        # call measured, loaded machine); the same floats as the block-diagonal dot (the zero
        # blocks add exact zeros; test_speed_paths).  Two joints keep the block-diagonal
        # product (3.2 vs 3.7 us).
        self._stacked = None
        if self.n >= STACKED_HIDDEN_JOINTS:
            hidden1 = weights.layers[0][0][0].shape[0]
            self._stacked = (np.stack([joint[1][0] for joint in weights.layers]),
                             np.empty((self.n, self.W[1].shape[0] // self.n, 1)),
                             hidden1)

    def kernel_arrays(self):
        """
        Return the actors packed for ``control.kernels.compensator_tick``: (net, dims).

        net: the blocks of ``kernels.ACTOR_BLOCKS`` flattened one after the other (per joint
        the feature scales and clip, w1 and w2 transposed, the biases, w3, the expert
        prior's fold and gain, a_max), the first layer with the scales folded in when there
        is no feature clip (as :meth:`forward` uses it); dims: (mode, prior, f, h1, h2), mode
        0: no clip, 1: hard clip, 2: tanh squash.  Built once; None if an actor has more
        than one output.
        """
        if self._kernel_arrays is None:
            self._kernel_arrays = self._build_kernel_arrays()
        return self._kernel_arrays or None

    def _build_kernel_arrays(self):
        n, f = self.n, self.weights.obs_dim
        h1, h2 = self.W[0].shape[0] // n, self.W[1].shape[0] // n
        if self.W[2].shape[0] != n:
            return ()
        w1 = np.stack([self.W[0][j * h1:(j + 1) * h1, j * f:(j + 1) * f].T for j in range(n)])
        w2 = np.stack([self.W[1][j * h2:(j + 1) * h2, j * h1:(j + 1) * h1].T for j in range(n)])
        w3 = np.stack([self.W[2][j, j * h2:(j + 1) * h2] for j in range(n)])
        mode = 0 if self.clip is None else (1 if self.squash is None else 2)
        clip = np.zeros((n, f)) if self.clip is None else self.clip.reshape(n, f)
        fold, gain = np.zeros((n, 2, f)), np.zeros(n)
        if self._prior is not None:
            matrix, gain, _ = self._prior
            for j in range(n):
                fold[j, 0] = matrix[j, j * f:(j + 1) * f]
                fold[j, 1] = matrix[n + j, j * f:(j + 1) * f]
        blocks = (self.scale, clip, w1, self.b[0], w2, self.b[1], w3, self.b[2], fold, gain,
                  self.a_max)
        net = np.concatenate([np.asarray(b, dtype=np.float64).ravel() for b in blocks])
        dims = np.array([mode, self._prior is not None, f, h1, h2], dtype=np.int64)
        return net, dims

    def prior_logit(self, raw):
        """
        Return z_prior (shape (n,) or (m, n)) of raw features, or 0 without a prior.

        :func:`prior_logit` folded into one product (:func:`_folded_prior`): the same to
        rounding (test_expert_prior), about half the numpy calls of the tick.
        """
        if self._prior is None:
            return 0.0
        fold, gain, n = self._prior
        y = raw.dot(fold.T) if raw.ndim > 1 else fold.dot(raw)
        z = y[..., :n]
        z += gain * np.tanh(y[..., n:])
        return z

    def forward(self, raw):
        """
        Return tanh(z_prior + mu(Gamma)) of the joints (normalised action) from raw features.

        z_prior = 0 without a prior (:meth:`prior_logit`).
        """
        x = raw = np.asarray(raw, dtype=np.float64)
        if self.clip is not None:
            x = normalise_features(x, self.scale, self.clip, self.squash)
        W, b = self.W, self.b
        if x.ndim == 1:
            h1, h2, out = self._h
            np.dot(W[0], x, out=h1)
            h1 += b[0]
            np.maximum(h1, 0.0, out=h1)
            if self._stacked is None:
                np.dot(W[1], h1, out=h2)
            else:
                blocks, product, hidden1 = self._stacked
                np.matmul(blocks, h1.reshape(self.n, hidden1, 1), out=product)
                h2 = product.reshape(-1)
            h2 += b[1]
            np.maximum(h2, 0.0, out=h2)
            np.dot(W[2], h2, out=out)
            out += b[2]
            if self._prior is not None:
                out += self.prior_logit(raw)
            return np.tanh(out)
        h = np.maximum(x @ self.WT[0] + b[0], 0.0)
        h = np.maximum(h @ self.WT[1] + b[1], 0.0)
        out = h @ self.WT[2] + b[2]
        if self._prior is not None:
            out += self.prior_logit(raw)
        return np.tanh(out)


class Compensator:
    """
    The DDPG-NNFTSMC compensator: signals in, compensation torque a (N m, shape (2,)) out.

    Each tick it estimates D over the last tick (:func:`tde_estimate`, from the previous and
    current velocities and the torque applied last tick), builds Gamma_j = (e1, e2, s, d_hat,
    a_prev) for both joints and evaluates both actors (no exploration noise: eq. 27 with N_t
    removed).  The signals follow ``controllers.SIGNAL_NAMES``.  ``set_weights`` swaps the
    actors atomically between two ticks (one reference assignment); the state survives it.

    Parameters
    ----------
    weights : ActorWeights
        The actors (validated).
    nominal : NominalModel or None
        The law's nominal model M~, C~ (eq. 2), used by the time-delay estimate.  None: the
        law binds its own with :meth:`bind` (DDPG-NNFTSMC does); until then the paper's
        nominal model rho^ = rho (Table 2) is used.
    dt : float
        Control period, s.

    """

    def __init__(self, weights, nominal=None, dt=0.001):
        self._actors = NumpyActors(weights)
        self.exploration_sigma = 0.0
        self._rng = None
        self.bind(nominal, dt)
        self.reset()

    def bind(self, nominal, dt):
        """Use the law's nominal model (rho^) and control period dt (s) from the next tick."""
        if nominal is None:
            from ..arm.dynamics import ArmParameters, NominalModel
            nominal = NominalModel.from_params(ArmParameters())
        self.nominal = nominal
        self._closed_form = getattr(nominal, 'terms', None) is not None
        self.dt = float(dt)
        self._kernels = None
        if not self._closed_form:  # a URDF arm: the compiled tick (numba; not the paper arm)
            from ..control import kernels
            from ..control.controllers import state_terms
            kernels.ensure_warm('compensator')
            self._kernels, self._state_terms = kernels, state_terms(nominal)
            n = self._actors.n
            self._no_terms = (np.zeros((n, n)), np.zeros(n))
            for a in self._no_terms:
                a.flags.writeable = False  # the array types of mass_and_bias's (read-only)
            # The compiled tick's memory (kernels.COMPENSATOR_STATE_BLOCKS), and views of it.
            state = self._state = np.zeros(kernels.compensator_state_size(n))
            state[1] = self.dt
            self._prev_view = state[2:2 + 2 * n]
            self._a_view = state[2 + 2 * n:2 + 3 * n]
            self._d_view = state[2 + 3 * n:2 + 4 * n]
            self._u_view = state[2 + 4 * n:2 + 5 * n]
            self._raw_view = state[2 + 5 * n:]

    def reset(self):
        """Forget the previous tick (the first tick after a reset uses d_hat = 0)."""
        n = self._actors.n
        self._prev = None
        self._prev_terms = None  # M~, bias~ of the previous tick's q, dq, if handed in
        self._a_prev = (0.0,) * n
        self.d_hat = (0.0,) * n
        self.last_raw = None
        self.last_u = None

    # The last tick's d_hat, raw features and normalised action: the compiled tick leaves
    # them in its state array (converted when read), the numpy path sets them.
    _in_state = False

    @property
    def d_hat(self):
        """Return the last time-delay estimate D (N m, a tuple of n)."""
        return tuple(self._d_view.tolist()) if self._in_state else self._d_hat

    @d_hat.setter
    def d_hat(self, value):
        self._in_state = False
        self._d_hat = value

    @property
    def last_raw(self):
        """Return the last raw features (5 n,: e1, e2, s, d_hat, a_prev per joint) or None."""
        return self._raw_view.copy() if self._in_state else self._last_raw

    @last_raw.setter
    def last_raw(self, value):
        self._in_state = False
        self._last_raw = value

    @property
    def last_u(self):
        """Return the last normalised action u (n,) in [-1, 1], or None."""
        return self._u_view.copy() if self._in_state else self._last_u

    @last_u.setter
    def last_u(self, value):
        self._in_state = False
        self._last_u = value

    @property
    def weights(self):
        """Return the :class:`ActorWeights` in use."""
        return self._actors.weights

    @property
    def version(self):
        """Return the version of the weights in use."""
        return self._actors.weights.version

    @property
    def n_joints(self):
        """Return the number of joints (actors) of the weights in use."""
        return self._actors.n

    def set_weights(self, weights):
        """Swap in validated :class:`ActorWeights` (takes effect on the next tick)."""
        weights.validate(OBS_DIM)
        if weights.n_joints != self._actors.n:
            raise WeightError(f'expected {self._actors.n} actors, got {weights.n_joints}')
        self._actors = NumpyActors(weights)

    def try_set_flat(self, data, dims=None, min_version=None):
        """
        Validate a flat weight vector and swap it in; return (ok, reason).

        On any problem the current actors stay and ``reason`` says why.
        """
        try:
            weights = ActorWeights.from_flat(data, dims, OBS_DIM, min_version, self._actors.n)
        except WeightError as exc:
            return False, str(exc)
        self._actors = NumpyActors(weights)
        return True, 'accepted version %d' % weights.version

    def __call__(self, signals):
        """
        Return the compensation torque a (N m), a numpy array of shape (n,).

        ``signals`` has the layout ``controllers.signal_names(n)``: 10 blocks of n values (q,
        dq, q_d, dq_d, ddq_d, e1, e2, s, tau_prev, tau_base), n the actors' joints.
        """
        actors = self._actors
        if self._kernels is not None and isinstance(signals, np.ndarray):
            arguments = self.tick_arguments()
            if arguments is not None:
                a = np.empty(actors.n)
                self._kernels.compensator_tick(signals, *arguments, a)
                return a
        n = actors.n
        x = signals.tolist()
        prev = self._prev  # q, dq of the previous tick
        if prev is None:
            d = (0.0,) * n
        elif self._closed_form:  # the paper arm's fast path (tde_estimate_joints' first case)
            d = tde_estimate(self.nominal, prev[1], prev[2], prev[3], x[2], x[3], x[16], x[17],
                             self.dt)
        else:
            d = tde_estimate_joints(self.nominal, prev[:n], prev[n:], x[n:2 * n],
                                    x[8 * n:9 * n], self.dt)
        self._prev = x[:2 * n]
        self.d_hat = d
        raw = [0.0] * (5 * n)  # per joint: e1, e2, s, d_hat, a_prev (FEATURE_NAMES)
        raw[0::5], raw[1::5], raw[2::5] = x[5 * n:6 * n], x[6 * n:7 * n], x[7 * n:8 * n]
        raw[3::5], raw[4::5] = d, self._a_prev
        raw = np.array(raw)
        u = actors.forward(raw)
        if self.exploration_sigma > 0.0:
            # Eq. 27 while learning online: a_t = mu(Gamma_t) + N_t (normalised), clipped.
            u = np.clip(u + self.exploration_sigma * self._rng.standard_normal(n), -1.0, 1.0)
        self.last_raw = raw
        self.last_u = u
        self._a_prev = tuple(u.tolist())
        return u * actors.a_max

    def tick_arguments(self, terms=None):
        """
        Return (M~, bias~ of the previous tick, state, net, dims) of the compiled tick, or None.

        The arguments of ``control.kernels.compensator_tick`` (and of the law's
        ``kernels.ddpg_nnftsmc_tick``) after the signals: None on the paper arm, with
        exploration noise or actors with more than one output (:meth:`__call__`'s numpy path
        then).  The caller runs the kernel right away: the tick's memory (the previous q, dq,
        a_prev) is the state array from here on, and d_hat, last_raw, last_u are read from it.
        ``terms``: (M~, bias~) of this tick's q, dq if the caller has them (the law), kept for
        the next tick's estimate instead of looking them up again.
        """
        if self._kernels is None or self.exploration_sigma > 0.0:
            return None
        packed = self._actors.kernel_arrays()
        if packed is None:
            return None
        state, prev = self._state, self._prev
        if prev is None:
            state[0] = 0.0
            mass, bias = self._no_terms
        else:
            if prev is not self._prev_view:  # left by the numpy path: a list
                self._prev_view[:] = prev
                self._prev = self._prev_view
                self._prev_terms = None
            state[0] = 1.0
            mass, bias = self._prev_terms or self._state_terms(self._prev_view)
        self._prev_terms = terms
        if self._a_prev is not self._a_view:
            self._a_view[:] = self._a_prev
            self._a_prev = self._a_view
        self._prev = self._prev_view  # the kernel writes this tick's q, dq there
        self._in_state = True
        return mass, bias, state, *packed

    def set_exploration(self, sigma, seed=None):
        """Add Gaussian noise of std ``sigma`` to the normalised action (eq. 27); 0: none."""
        self.exploration_sigma = float(sigma)
        self._rng = np.random.default_rng(seed)


def benchmark_inference(compensator, n=20000, seed=0):
    """
    Time ``compensator(signals)`` over n calls on random signals; return p50, p99 in us.

    The signals are fresh random vectors of the :data:`controllers.SIGNAL_NAMES` layout
    (errors of realistic size), prepared before timing.
    """
    rng = np.random.default_rng(seed)
    joints = compensator.n_joints
    x = rng.normal(0.0, 0.05, (n, 10 * joints))
    x[:, 8 * joints:] *= 1000.0  # tau_prev, tau_base: N m
    compensator.reset()
    clock = time.perf_counter_ns
    out = np.empty(n)
    for k in range(n):
        sig = x[k]
        c0 = clock()
        compensator(sig)
        out[k] = clock() - c0
    us = out / 1000.0
    return {'p50_us': float(np.percentile(us, 50)), 'p99_us': float(np.percentile(us, 99)),
            'max_us': float(us.max()), 'calls': int(n)}


def save_checkpoint(path, weights, metadata=None):
    """
    Write the actors (flat vector + layout) and JSON metadata to an .npz file.

    Keys: ``data`` (float64), ``labels`` (str), ``sizes``, ``strides`` (int64) and
    ``metadata`` (a JSON string: design, training command, seed, results).  The archive's
    entries carry a fixed date (1980-01-01), so the same weights and metadata give the same
    bytes (``np.savez`` stamps the current time: two identical runs would not ``cmp``).
    """
    data, dims = weights.to_flat()
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    arrays = {'data': data, 'labels': np.array([d[0] for d in dims]),
              'sizes': np.array([d[1] for d in dims], dtype=np.int64),
              'strides': np.array([d[2] for d in dims], dtype=np.int64),
              'metadata': np.array(json.dumps(metadata or {}, sort_keys=True))}
    with zipfile.ZipFile(path, 'w', compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(key + '.npy', date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, 'w', force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)


def load_checkpoint(path):
    """
    Read an .npz checkpoint written by :func:`save_checkpoint`; return (weights, metadata).

    Raises :class:`WeightError` (and nothing else) for any file that is not a valid
    checkpoint: missing, unreadable, empty, truncated or corrupt (not a zip archive, bad
    CRC), an ``.npy`` array or another file renamed ``.npz``, missing keys, pickled objects,
    bad metadata JSON, or weights that do not validate.
    """
    try:
        # A regular file only: a FIFO or /dev/stdin is refused at once, never waited on.
        handle = open_regular(path, max_bytes=MAX_CHECKPOINT_BYTES)
    except OSError as exc:
        raise WeightError(f'cannot read checkpoint {path}: {_reason(exc)}') from exc
    with handle:
        try:
            archive = np.load(handle, allow_pickle=False)
        except _READ_ERRORS as exc:
            raise WeightError(f'cannot read checkpoint {path}: {_reason(exc)}') from exc
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise WeightError(f'cannot read checkpoint {path}: not an .npz archive (a single '
                              f'array of shape {getattr(archive, "shape", "?")}: an .npy '
                              'file?)')
        try:
            with archive as f:
                big = [i for i in f.zip.infolist() if i.file_size > MAX_CHECKPOINT_BYTES]
                if big:
                    raise WeightError(f'entry {big[0].filename[:40]!r} inflates to '
                                      f'{big[0].file_size} bytes (more than '
                                      f'{MAX_CHECKPOINT_BYTES})')
                data = f['data']
                dims = list(zip(f['labels'].tolist(), f['sizes'].tolist(),
                                f['strides'].tolist()))
                metadata = json.loads(str(f['metadata'])) if 'metadata' in f.files else {}
            weights = ActorWeights.from_flat(data, dims, n_joints=None)
        except WeightError as exc:
            raise WeightError(f'checkpoint {path}: {exc}') from exc
        except _READ_ERRORS as exc:
            raise WeightError(f'cannot read checkpoint {path}: {_reason(exc)}') from exc
    return weights, metadata


#: Largest checkpoint file read, and largest entry inflated from it, bytes (the shipped one
#: is 55 kB).
MAX_CHECKPOINT_BYTES = 64 << 20


#: What numpy, zipfile and zlib raise on a bad file (an empty one is an EOFError, a truncated
#: one a zipfile.BadZipFile, an .npy one opened as an archive a TypeError, ...).
_READ_ERRORS = (OSError, EOFError, KeyError, IndexError, TypeError, ValueError,
                zipfile.BadZipFile, zlib.error, UnicodeDecodeError, OverflowError,
                MemoryError)


def _reason(exc):
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
    return f'{type(exc).__name__}: {text}'


#: Robot names a shipped checkpoint may be named after (``ddpg_compensator_<robot>.npz``).
_CHECKPOINT_NAME = re.compile(r'[A-Za-z0-9_\-]+')


def checkpoint_robot(metadata):
    """Return the arm a checkpoint's metadata says it was trained for ('paper_arm' if none)."""
    robot = metadata.get('robot') if isinstance(metadata, dict) else None
    return robot if isinstance(robot, str) and robot else 'paper_arm'


def default_checkpoint_path(robot=None):
    """
    Return the shipped checkpoint of an arm (source tree or installed share/), or None.

    ``robot`` None or 'paper_arm': ``checkpoints/ddpg_compensator.npz`` (two actors); a URDF
    arm's name (a scenario's ``robot.name``: 'ur5', 'panda'):
    ``checkpoints/ddpg_compensator_<robot>.npz``, None when none ships for it.
    """
    if robot in (None, '', 'paper_arm'):
        return find_shipped_file('checkpoints', 'ddpg_compensator.npz')
    if not (isinstance(robot, str) and _CHECKPOINT_NAME.fullmatch(robot)):
        return None
    return find_shipped_file('checkpoints', f'ddpg_compensator_{robot}.npz')


def load_compensator(path, nominal=None, dt=0.001, robot=None):
    """
    Return a :class:`Compensator` with the actors of checkpoint ``path`` (see ``bind``).

    ``robot`` (an arm's name, 'paper_arm' for the paper's; default: the ``name`` of a URDF
    ``nominal`` model; no check without either) must be the arm the checkpoint was trained
    for (its metadata's ``robot``), else :class:`WeightError` with one line naming both.  A
    checkpoint whose metadata names no arm is the paper arm's when it has two actors (the
    shipped file predates the field) and is checked by its actor count only otherwise: a
    checkpoint with another number of actors than the arm has joints is refused when the law
    takes it (``DDPGNNFTSMC.set_compensator``).
    """
    weights, metadata = load_checkpoint(path)
    if robot is None:
        robot = getattr(nominal, 'name', None)
    named = isinstance(metadata, dict) and isinstance(metadata.get('robot'), str)
    if robot is not None and (named or weights.n_joints == 2):
        trained = checkpoint_robot(metadata)
        if trained != robot:
            raise WeightError(f'checkpoint {path} was trained for {trained} '
                              f'({weights.n_joints} joints), not {robot}')
    return Compensator(weights, nominal, dt)
