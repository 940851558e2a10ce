"""
The nominal model of many URDF arms at once, for vectorised training (issue 22).

A URDF arm's nominal model with the scenario's model error e is the URDF model with every
link's mass and rotational inertia scaled by (1 + e) (``UrdfModel.perturbed(inertia_error=e)``,
:func:`.robot_plant.plant_and_model`).  Rigid-body dynamics are linear in the inertial
parameters, so that model's inverse dynamics is (1 + e) times the URDF's::

    M~(q) v + C~(q, dq) dq + G~(q) = (1 + e) RNEA_urdf(q, dq, v)          (eq. 2), N m

:class:`BatchNominal` evaluates it for K arms, each with its own e, in one
``pin.rneaInParallel`` call (pinocchio's batched RNEA over a ``ModelPool``).  The law needs
exactly this product (bias~ + M~ v of ``controllers.coupling``) and so does the time-delay
estimate (``tde_estimate_joints``: M~(q_prev) ddq + bias~(q_prev, dq_prev)), so no mass matrix
is formed.  Measured on this machine (2 cores, loaded, Panda, K = 64, numbers per call of all
arms): ``rneaInParallel`` 0.66 ms, a Python loop over ``pin.rnea`` 2.7 ms, a loop over
``pin.crba`` plus ``pin.nonLinearEffects`` (M~ and bias~ apart) 3.9 to 4.3 ms.
"""

import numpy as np

from .robot_model import RobotModelError


class BatchNominal:
    """
    bias~ + M~ v of K arms sharing one URDF model, each with its own model error.

    Parameters
    ----------
    model : UrdfModel
        The URDF model (no payload: the nominal model does not know it).
    model_error : array_like
        e per arm, shape (K,), each > -1: arm k's nominal links are (1 + e_k) the URDF's.
    threads : int
        OpenMP threads of the batched RNEA.

    """

    def __init__(self, model, model_error, threads=1):
        err = np.asarray(model_error, dtype=float).reshape(-1)
        if err.size == 0 or not np.all(np.isfinite(err)) or np.any(err <= -1.0):
            raise RobotModelError(f'model_error: K finite values > -1, got {err.tolist()}')
        self.model = model
        self.k, self.n = err.size, model.n
        self.scale = (1.0 + err)[:, None]
        self.threads = max(1, int(threads))
        self._pin = model.pin
        self._pool = model.pin.ModelPool(model.model, self.threads)

    def computed_torque(self, q, dq, v):
        """Return bias~(q, dq) + M~(q) v for arrays (K, n) (rad, rad/s, rad/s^2), N m (K, n)."""
        q = self.model.pin_q(np.asarray(q, dtype=float))
        tau = self._pin.rneaInParallel(self.threads, self._pool, q.T, np.asarray(dq).T,
                                       np.asarray(v).T)
        return self.scale * np.asarray(tau).reshape(self.n, self.k).T
