"""The static pre-solve's saddle matrix (initial_state._saddle_matrix) against the construction it replaced.

Reference: K.tolil(), the first node's 12 x 12 block set to K + H there, the joint Jacobian put into a lil matrix and
sp.bmat([[K, J^T], [J, None]], format="csc") (main up to c2fbbe6).  The two must be the same CSC arrays, bit for
bit, so that spsolve, and with it every run's initial state and results.csv, are unchanged.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from fmus.structural import initial_state
from fmus.structural.assembly import BoomStructure, StructuralConfig


def _reference(K, H11, Jn, nb):
    K = K.tolil()
    K[:12, :12] = K[:12, :12] + H11
    J = sp.lil_matrix((Jn.shape[0], nb))
    J[:, :12] = Jn
    return sp.bmat([[K.tocsc(), J.T.tocsc()], [J.tocsc(), None]], format="csc")


@pytest.mark.parametrize("cfg", [dict(elements=6), dict(elements=3, root_joint="paper"),
                                 dict(elements=5, section="rectangle", hub="clamped")])
@pytest.mark.parametrize("straight", [True, False])
def test_saddle_matrix_is_the_bmat_construction(cfg, straight):
    model = BoomStructure(StructuralConfig(**cfg), compiled=False)
    rng = np.random.default_rng(7)
    n = cfg["elements"]
    L, _, _ = model.length(0.0)
    qh = model.qh0.copy()
    root, u, v, w = model._root_frame(qh)
    q = model.mesh.reference_configuration(L, root=root, axis=u, y_axis=v)
    lam = np.zeros(model.n_joint)
    if not straight:           # the straight start has exact zeros in K and Jn; a deflected one has none
        q = q + 1e-4 * rng.standard_normal(q.size)
        lam = rng.standard_normal(model.n_joint)
    _, dQ_e = model.elements.elastic_forces(model.mesh.gather(q), L / n, jacobian=True)
    _, _, Jn, H = model.joint(qh, q[:12], lam=lam)
    K = model.mesh.assemble_matrix(dQ_e)
    K_f = sp.random(q.size, q.size, density=0.05, random_state=3, format="csr")   # a load tangent (steady spin)
    for Kt in (K, (K + K_f).tocsr()):
        new = initial_state._saddle_matrix(Kt, H[12:, 12:], Jn, q.size)
        ref = _reference(Kt, H[12:, 12:], Jn, q.size)
        assert new.shape == ref.shape and new.nnz == ref.nnz
        assert np.array_equal(new.indptr, ref.indptr) and np.array_equal(new.indices, ref.indices)
        assert np.array_equal(new.data, ref.data)
