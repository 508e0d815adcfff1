"""Shared test fixtures: the paper's two designs as sealed gain sets, and a stand-in for supervisor.pipeline.

Imported by the test modules (``from loophelpers import ...``); pytest puts this folder on sys.path.
"""
from __future__ import annotations


import numpy as np
import scipy.linalg

from contract import gainset
from contract.scaling import Converter
from supervisor.quantise import quantise

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]])
B = np.array([0.968, 0.264, 0.235])
C = np.array([1.0, 0.0, 0.0])
F = np.array([1.0, 0.632, 0.632 ** 2])
K_R1 = np.array([0.58540, 0.0, 0.58540, 0.31732])
ADC = Converter.from_range(12, -2.0, 4.0)
DAC = Converter.from_range(12, -2.0, 2.0)
DESIGNS = {"r1": (1.0, 0.0), "r02": (0.2, 0.8)}


def paper_K(r: float, alpha: float) -> np.ndarray:
    """The paper's gain: r = 1 the printed K; otherwise the stabilising DARE solution of (2.6), Q = diag(1,0,0,0), h = 1."""
    if r == 1.0 and alpha == 0.0:
        return K_R1
    n = A.shape[0]
    Abar = np.block([[np.ones((1, 1)), (C @ A)[None, :]], [np.zeros((n, 1)), A]])
    Bbar = np.concatenate([[C @ B], B])[:, None]
    At, Bt = (Abar - alpha * np.eye(n + 1)) / r, Bbar / r
    Q = np.diag([1.0, 0.0, 0.0, 0.0])
    P = scipy.linalg.solve_discrete_are(At, Bt, Q, np.array([[1.0]]))
    K = np.linalg.solve(1.0 + Bt.T @ P @ Bt, Bt.T @ P @ At).reshape(-1)
    poles = np.linalg.eigvals(Abar - Bbar @ K[None, :])
    assert np.all(np.abs(poles - alpha) < r), poles
    return K


def model_dict() -> dict:
    return {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "dt": 1.0}


def paper_doc(design: str = "r1", node: int = 1, version: int = 1) -> dict:
    r, alpha = DESIGNS[design]
    return quantise(A, B, C, paper_K(r, alpha), F, adc=ADC, dac=DAC, u_min=-2.0, u_max=2.0, node=node,
                    version=version, design={"model": model_dict(), "plant_model": model_dict(), "r": r,
                                             "alpha": alpha})


def paper_gainset(design: str = "r1", node: int = 1, version: int = 1) -> gainset.GainSet:
    return gainset.parse(paper_doc(design, node, version))
