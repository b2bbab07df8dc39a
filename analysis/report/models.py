"""The report's statistical models of recorded data (docs/design.md §7).

:func:`crash_models`: a Poisson GLM of crashes on level × agent kind, and a Poisson GEE
grouped by participant when there are at least three; :func:`rating_models`: a
MixedLM of probe ratings on the shadow model's HL SoC with a random intercept per
participant (OLS for one participant). Each returns, per model, its estimates or why
it could not be estimated, instead of failing on small data.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pandas as pd


def crash_models(tab: pd.DataFrame) -> dict[str, Any]:
    """Poisson GLM (and GEE by participant when possible) of crashes on level × kind."""
    import statsmodels.api as sm
    import statsmodels.formula.api as smf

    res: dict[str, Any] = {"n_runs": int(len(tab))}
    if len(tab) < 3:
        res["glm"] = {"estimated": False, "why": f"only {len(tab)} runs"}
        return res
    if tab["crashes"].sum() == 0:
        res["glm"] = {
            "estimated": False,
            "why": "no crashes at all: every rate is 0, nothing to model",
        }
        return res
    terms = []
    if tab["level"].nunique() > 1:
        terms.append("C(level)")
    if tab["kind"].nunique() > 1:
        terms.append("C(kind)")
    formula = "crashes ~ " + (" * ".join(terms) if terms else "1")
    for name, f in (("glm", formula), ("glm_main_effects", formula.replace(" * ", " + "))):
        if name == "glm_main_effects" and " * " not in formula:
            break
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fit = smf.glm(f, data=tab, family=sm.families.Poisson()).fit()
            if not np.all(np.isfinite(fit.bse)) or np.any(fit.bse > 1e3):
                raise ValueError("some rates are 0 in a cell (quasi-separation): SEs are unbounded")
            res[name] = {
                "estimated": True,
                "formula": f,
                "coef": fit.params.to_dict(),
                "se": fit.bse.to_dict(),
                "p": fit.pvalues.to_dict(),
                "aic": float(fit.aic),
                "deviance": float(fit.deviance),
                "pearson_chi2_per_df": float(fit.pearson_chi2 / max(fit.df_resid, 1)),
            }
        except Exception as exc:  # noqa: BLE001 - reported, not raised
            res[name] = {"estimated": False, "formula": f, "why": str(exc).splitlines()[0]}
    if tab["participant"].nunique() >= 3:
        f = formula.replace(" * ", " + ")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gee = smf.gee(
                    f,
                    groups="participant",
                    data=tab,
                    family=sm.families.Poisson(),
                    cov_struct=sm.cov_struct.Exchangeable(),
                ).fit()
            res["gee"] = {
                "estimated": True,
                "formula": f,
                "groups": "participant",
                "coef": gee.params.to_dict(),
                "robust_se": gee.bse.to_dict(),
                "p": gee.pvalues.to_dict(),
            }
        except Exception as exc:  # noqa: BLE001
            res["gee"] = {"estimated": False, "formula": f, "why": str(exc).splitlines()[0]}
    else:
        res["gee"] = {
            "estimated": False,
            "why": f"{tab['participant'].nunique()} participants (need >= 3)",
        }
    return res


def rating_models(tab: pd.DataFrame) -> dict[str, Any]:
    """MixedLM of probe ratings on shadow-model HL SoC, random intercept per participant."""
    import statsmodels.formula.api as smf

    res: dict[str, Any] = {"n_pairs": int(len(tab))}
    if len(tab) < 3:
        res["mixedlm"] = {
            "estimated": False,
            "why": f"only {len(tab)} rating/model pairs (run replay --shadow)",
        }
        return res
    d = tab.dropna(subset=["rating", "hl_soc"])
    if d["hl_soc"].nunique() < 2 or d["rating"].nunique() < 2:
        res["mixedlm"] = {"estimated": False, "why": "no variation in ratings or in model HL SoC"}
        return res
    groups = d["participant"].nunique()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if groups >= 2:
                fit = smf.mixedlm("rating ~ hl_soc", d, groups=d["participant"]).fit()
                kind = "mixedlm"
            else:
                fit = smf.ols("rating ~ hl_soc", d).fit()
                kind = "ols (one participant: no random effect)"
        res["mixedlm"] = {
            "estimated": True,
            "model": kind,
            "coef": fit.params.to_dict(),
            "se": fit.bse.to_dict(),
            "p": fit.pvalues.to_dict(),
            "groups": int(groups),
        }
    except Exception as exc:  # noqa: BLE001
        res["mixedlm"] = {"estimated": False, "why": str(exc).splitlines()[0]}
    return res
