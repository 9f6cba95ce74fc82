"""Analysis of a drumsim run directory: the measurements of docs/MODEL.md §10 (paper §4) and Figs. 4–9.

Entry point: :func:`analyze_run`. The measurements are freud-style objects in
:mod:`drumsim.analysis.measures` (construct with parameters, ``.compute(...)``, read attributes),
with pure numpy functions underneath; :mod:`drumsim.io.reader` reads the run-directory
contract, :mod:`~drumsim.analysis.stages` splits it into Ω stages, :mod:`~drumsim.analysis.plots`
draws the figures and :mod:`~drumsim.analysis.movie` the movie.
"""

from .measures import (
    PAPER_THETA_C_DEG,
    AvalancheImpulses,
    ComInclination,
    CriticalOmega,
    FlowFluctuation,
    FreeSurface,
    MassBalance,
    SurfaceSeries,
    ThetaOmegaFit,
)
from .pipeline import STAGE_FIELDS, RunAnalysis, StageResult, analyze_run
from drumsim.io.reader import RunData, open_run
from .stages import Stage, StageTable

__all__ = [
    "analyze_run",
    "RunAnalysis",
    "StageResult",
    "STAGE_FIELDS",
    "RunData",
    "open_run",
    "Stage",
    "StageTable",
    "FlowFluctuation",
    "ComInclination",
    "FreeSurface",
    "SurfaceSeries",
    "AvalancheImpulses",
    "ThetaOmegaFit",
    "CriticalOmega",
    "MassBalance",
    "PAPER_THETA_C_DEG",
]
