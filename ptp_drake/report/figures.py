"""The paper's figures, claims and our known differences: the tables the report is built from.

* :data:`SIM_FIGURES` (Figs. 6-28), :data:`EXTRA_FIGURES`, :data:`ARM_FIGURES` (Figs. 29-36) and
  :data:`ARM_CLAIM_RUNS` (Section 9 runs without a figure) say which run each picture shows;
* :data:`PAPER_CLAIMS` / :data:`ARM_CLAIMS` hold the paper's statement about each run;
* :data:`DIFFERENCES` holds the caption texts of README "Where this project and the paper differ".
"""

from __future__ import annotations

import dataclasses as dc

LAWS_ORDER = ("constant", "current")
SCENARIOS_ORDER = ("ideal", "misaligned", "misaligned-flipped-x")

#: End reasons that are failures (the paper's "diverged" / "joint limit" are compared as failures).
FAILURES = ("diverged", "joint_limit", "laser_missed_plane", "singular_features", "spot_left_image")

#: Where this project and the paper differ (docs/paper_differences.md,
#: docs/stability_vs_paper.md), keyed for the captions.
DIFFERENCES = {
    "eq41": "Eq. 41 prints α = A/C; the consistent convention (eqs. 42, 102, 117, 119) is α = -A/C, "
    "β = -B/C, γ = -D/C, which we use.",
    "plane_direction": "At the goal the laser direction (u_xz, u_yz) of eq. 52 is not observable; we identify "
    "it on the first image by a global scan and keep a weak prior (weight 1e-3), otherwise "
    "the loop gain under misalignment drops to σ = (0.18, 0.47, 0.54).",
    "image_bounds": "With the Section 9 camera and the Section 5.1.2 misalignment the desired spot 1 is at "
    "pixel (490, 981), outside the 782×582 image: the paper's simulation cannot have enforced "
    "the image bounds, so the misaligned scenario does not (image_bounds: false). Only 3 of the 48 readings "
    "of the rotation (order × signs) keep the four spots in the image (by 0.1-6.2 px): +15° about X, -9° "
    "about Y, -12° about Z; in each of them s = (y1, x2, y3, x4) diverges as Section 6.4.2 reports.",
    "rotation": "The misalignment rotation '12° about Z, 9° about Y, -15° about X' is read as "
    "R_CL = Rz(12°) Ry(9°) Rx(-15°) (Drake RollPitchYaw).",
    "points_diverge": "Section 6.4.2 reports that s = (y1, x2, y3, x4) rapidly diverges under the Section 5.1.2 "
    "errors; with the rotation read as printed (-15° about X) our run converges: the linearized "
    "loop has σ = 0.351, 0.979, 2.600 (all > 0) and t = (4, 10) cm is inside t_x² + t_y² < 2L² "
    "(eq. 63). With +15° about X (scenario misaligned-flipped-x) it leaves the plane after "
    "7.6 s, as the paper reports, although it is still locally stable: the divergence is global, "
    "and every other claim of Sections 5-8 holds in both readings.",
    "angles": "The angles α_j (eq. 93) take k = j-1, i = j+1 (the other choice flips the sign of √2 in eq. "
    "100); eqs. 94, 100 are read as L_α13 = (0,0,0,2L/Z,0,0), L_α24 = (0,0,0,0,2L/Z,0); eqs. 98-99 "
    "as α13n = α13/√a.",
    "area_intrinsics": "Eqs. 113-114 (intrinsic errors, area-angles) are wrong as printed; ours: "
    "1/√(KuKv), 2√(KuKv)/(Ku²+Kv²) (twice); all positive, so Table 2's ✓ stands.",
    "eq130": "Eq. 130 prints M22 = e2/4 + 1 (it is e2²/4 + 1) and eq. 131 det M = √(e2²+e3²+4)/4 "
    "(it is (e2²+e3²+4)/4).",
    "eq150": "Eq. 150 (closed-form X(t)) has two misprints: the last term of X(t), Y(t) is -b³Z*(a-2) "
    "(printed +) and Z(t) lacks the '+' before 2Z*(a - 2e^{λt}); corrected in "
    "ptp_drake.analytic.decoupled_fixed_point and checked against an RK4 integration of eq. 149 "
    "with the eq. 147 twist.",
    "eq156": "Eq. 156 prints lim Z(t) = (e1(0) L - 2Z* + h(0) Z*)/h(0) (0.638 m here); with D(0) = "
    "-(e1(0) L + 2Z*)/h(0) (eq. 124) it contradicts eq. 158, D(0) + Z* (-0.45 m), which the simulation "
    "confirms; the consistent form is -(e1(0) L + 2Z* - h(0) Z*)/h(0). Eqs. 154-155, 157 (X, Y) hold.",
    "corrected_signs": "Eqs. 178-179 have a t_x where t_y belongs (L_s'(e*) entry (1, 4), M entry (1, 2)); "
    "eqs. 182, 185, 188 have the opposite sign of the "
    "off-diagonal terms (σ is even in the angle, so the verdicts agree); eqs. 190-191 give "
    "diag(Kv, Kv, Ku) where we find diag(1/Kv, 1/Kv, 1/Ku).",
    "decoupled_roty": "Table 2 gives ✓ for s under Rot(Y, θ); we find it unstable for 14.48° < |θ| < ~21° "
    "(x2* = 0 at sin θ = L/Z*).",
    "eq82": "Eqs. 82-83 use L* L*^+ = I_4 (false for k = 4 > rank 3); f of eq. 74 only shares L* with "
    "Q = D W L*^+, hence only the local behaviour of s = (y1, x2, y3, x4).",
    "arm_joint_limit": "Section 9 reports that s' with the non-constant law under the large misalignment drove "
    "the robot into a joint limit; our simulated arm converges with every joint far from its "
    "limits (docs/arm.md), so the failure is most likely specific to the real robot (joint "
    "ranges, initial configuration, larger laser-direction errors than our 0.5°).",
    "arm_points": "Under the large misalignment s = (y1, x2, y3, x4) fails on our arm by a joint limit (the "
    "diverging motion drives wrist_1 to -π); the paper says 'diverged'. Both are failures.",
    "sprime_ideal": "Under ideal conditions T = I and x_q = 0, so s' = s (eq. 115) and e(0) is the same for both sets.",
}

#: The paper's statement about each (features, scenario, law): (expected outcome or None, text, where).
PAPER_CLAIMS = {
    ("plane", "ideal", "current"): ("converged", "pure exponential decrease, straight-line trajectory", "Fig. 7"),
    ("plane", "ideal", "constant"): ("converged", "strictly monotonic e and v, small lateral motion", "Fig. 8"),
    ("plane", "misaligned", "current"): ("converged", "robust against large misalignment", "Fig. 10"),
    ("plane", "misaligned", "constant"): ("converged", "robust against large misalignment", "Fig. 11"),
    ("points", "ideal", "constant"): ("converged", "not pure exponential; non-monotonic rotations", "Fig. 13"),
    ("points", "ideal", "current"): (None, "not simulated in the paper", "Section 6.4"),
    ("points", "misaligned", "constant"): ("diverged", "'rapidly diverged'", "Section 6.4.2"),
    ("points", "misaligned", "current"): (None, "not simulated in the paper", "Section 6.4.2"),
    ("points-combination", "ideal", "constant"): (
        None,
        "not simulated; same dynamics as points (eq. 86)",
        "Section 6.5",
    ),
    ("points-combination", "ideal", "current"): (None, "not simulated", "Section 6.5"),
    ("points-combination", "misaligned", "constant"): (
        None,
        "not simulated; same dynamics as points (eq. 86)",
        "Section 6.5",
    ),
    ("points-combination", "misaligned", "current"): (None, "not simulated", "Section 6.5"),
    ("area-angles", "ideal", "constant"): ("converged", "strictly monotonic e and v", "Fig. 15"),
    ("area-angles", "ideal", "current"): (None, "not simulated in the paper", "Section 7.4"),
    ("area-angles", "misaligned", "constant"): ("converged", "almost unaffected by the misalignment", "Fig. 16"),
    ("area-angles", "misaligned", "current"): (None, "not simulated in the paper", "Section 7.4"),
    ("decoupled", "ideal", "constant"): (
        "converged",
        "globally asymptotically stable; closed form eqs. 136-141",
        "Section 8.1.2, Fig. 26",
    ),
    ("decoupled", "ideal", "current"): ("converged", "pure exponential decrease (eq. 129)", "Section 8.1.1"),
    ("decoupled", "misaligned", "constant"): (
        None,
        "not simulated; 'quite sensitive to misalignment' (stable only for |t_x,y| < L, restricted Rot X)",
        "Section 8.3",
    ),
    ("decoupled", "misaligned", "current"): (None, "not simulated; sensitive to misalignment", "Section 8.3"),
    ("corrected", "ideal", "current"): ("converged", "exponential decrease, straight-line trajectory", "Fig. 24"),
    ("corrected", "ideal", "constant"): ("converged", "strictly monotonic e and v", "Fig. 25"),
    ("corrected", "misaligned", "current"): ("converged", "almost unaffected by the calibration errors", "Fig. 27"),
    ("corrected", "misaligned", "constant"): ("converged", "robust against the misalignment", "Fig. 28"),
}

# The flipped-X reading of the Section 5.1.2 sensor carries the same claims.
PAPER_CLAIMS.update(
    {
        (f, "misaligned-flipped-x", law): claim
        for (f, sc, law), claim in list(PAPER_CLAIMS.items())
        if sc == "misaligned"
    }
)


@dc.dataclass(frozen=True)
class FigureSpec:
    """One paper figure regenerated from a run.

    ``kind`` is ``servo`` (panels a-d), ``image`` (Figs. 6/9), ``experiment`` (a: e, b: ||e||, c: v,
    Figs. 30-36) or ``traces`` (Figs. 29/34).
    """

    number: int
    kind: str
    scenario: str
    features: str
    law: str
    paper_caption: str
    differences: tuple[str, ...] = ()


#: Figs. 6-28 (simulations; Figs. 12, 17-21 are maps, 14, 22, 23 drawings, 26 is ``sections.fig26_section``).
SIM_FIGURES = (
    FigureSpec(
        6,
        "image",
        "ideal",
        "plane",
        "current",
        "Simulation of the ideal system: initial (red) and desired (circles) spots, epipolar lines (blue).",
    ),
    FigureSpec(
        7,
        "servo",
        "ideal",
        "plane",
        "current",
        "Ideal system, s = (γ, β, α), non-constant law.",
        ("eq41", "plane_direction"),
    ),
    FigureSpec(
        8,
        "servo",
        "ideal",
        "plane",
        "constant",
        "Ideal system, s = (γ, β, α), constant law.",
        ("eq41", "plane_direction"),
    ),
    FigureSpec(
        9,
        "image",
        "misaligned",
        "plane",
        "current",
        "Large laser-cross misalignment: initial and desired spots, epipolar lines.",
        ("image_bounds", "rotation"),
    ),
    FigureSpec(
        10,
        "servo",
        "misaligned",
        "plane",
        "current",
        "Large misalignment and image noise, s = (γ, β, α), non-constant law.",
        ("plane_direction", "image_bounds", "rotation"),
    ),
    FigureSpec(
        11,
        "servo",
        "misaligned",
        "plane",
        "constant",
        "Large misalignment and image noise, s = (γ, β, α), constant law.",
        ("plane_direction", "image_bounds", "rotation"),
    ),
    FigureSpec(13, "servo", "ideal", "points", "constant", "Ideal system, s = (y1, x2, y3, x4), constant law."),
    FigureSpec(
        15,
        "servo",
        "ideal",
        "area-angles",
        "constant",
        "Ideal system, s = (a_n, α13n, α24n), constant law.",
        ("angles",),
    ),
    FigureSpec(
        16,
        "servo",
        "misaligned",
        "area-angles",
        "constant",
        "Large misalignment and image noise, s = (a_n, α13n, α24n), constant law.",
        ("angles", "image_bounds", "rotation"),
    ),
    FigureSpec(
        24, "servo", "ideal", "corrected", "current", "Ideal system, s', non-constant law.", ("sprime_ideal", "eq130")
    ),
    FigureSpec(
        25, "servo", "ideal", "corrected", "constant", "Ideal system, s', constant law.", ("sprime_ideal", "eq130")
    ),
    FigureSpec(
        27,
        "servo",
        "misaligned",
        "corrected",
        "current",
        "Large misalignment and image noise, s', non-constant law.",
        ("corrected_signs", "image_bounds", "rotation"),
    ),
    FigureSpec(
        28,
        "servo",
        "misaligned",
        "corrected",
        "constant",
        "Large misalignment and image noise, s', constant law.",
        ("corrected_signs", "image_bounds", "rotation"),
    ),
)

#: Runs without a paper figure that show where we differ (Section 6.4.2: no figure, the paper says diverged).
EXTRA_FIGURES = (
    (
        "points-misaligned",
        FigureSpec(
            0,
            "servo",
            "misaligned",
            "points",
            "constant",
            "No paper figure: Section 6.4.2 says this run 'rapidly diverged'.",
            ("points_diverge", "image_bounds", "rotation"),
        ),
    ),
)

#: Section 9 experiments (Figs. 29-36) on the arm.
ARM_FIGURES = (
    FigureSpec(
        29,
        "traces",
        "coarse",
        "points",
        "constant",
        "Coarse alignment: a) initial image, b) final image with the trace of each laser point.",
    ),
    FigureSpec(
        30, "experiment", "coarse", "points", "constant", "Coarse alignment, s = (y1, x2, y3, x4), constant law."
    ),
    FigureSpec(
        31,
        "experiment",
        "coarse",
        "area-angles",
        "constant",
        "Coarse alignment, s = (a_n, α13n, α24n), constant law.",
        ("angles",),
    ),
    FigureSpec(32, "experiment", "coarse", "corrected", "constant", "Coarse alignment, s', constant law."),
    FigureSpec(33, "experiment", "coarse", "corrected", "current", "Coarse alignment, s', non-constant law."),
    FigureSpec(
        34,
        "traces",
        "large-misalignment",
        "area-angles",
        "constant",
        "Large misalignment: a) initial image, b) final image with the trace of each laser point.",
    ),
    FigureSpec(
        35,
        "experiment",
        "large-misalignment",
        "area-angles",
        "constant",
        "Large misalignment, s = (a_n, α13n, α24n), constant law.",
        ("angles",),
    ),
    FigureSpec(
        36, "experiment", "large-misalignment", "corrected", "constant", "Large misalignment, s', constant law."
    ),
)

#: Section 9 runs the paper reports without a figure (the claims of the last paragraph of Section 9).
ARM_CLAIM_RUNS = (
    (
        "arm-large-misalignment-corrected-current",
        FigureSpec(
            0,
            "experiment",
            "large-misalignment",
            "corrected",
            "current",
            "No paper figure: Section 9 reports that s' with the non-constant law drove the robot into a joint limit.",
            ("arm_joint_limit",),
        ),
    ),
    (
        "arm-large-misalignment-points-constant",
        FigureSpec(
            0,
            "experiment",
            "large-misalignment",
            "points",
            "constant",
            "No paper figure: Section 9 reports that s = (y1, x2, y3, x4) diverged under the large misalignment.",
            ("arm_points",),
        ),
    ),
)

#: The paper's statement about each Section 9 run on the robot: (expected outcome, text, where).
ARM_CLAIMS = {
    ("points", "coarse", "constant"): (
        "converged",
        "converges, e not a pure exponential, velocities not monotonic",
        "Figs. 29-30",
    ),
    ("area-angles", "coarse", "constant"): ("converged", "converges, better fit than points", "Fig. 31"),
    ("corrected", "coarse", "constant"): ("converged", "monotonic decrease of e and v", "Fig. 32"),
    ("corrected", "coarse", "current"): ("converged", "converges, e not monotonic", "Fig. 33"),
    ("area-angles", "large-misalignment", "constant"): ("converged", "succeeded, almost monotonic", "Figs. 34-35"),
    ("corrected", "large-misalignment", "constant"): ("converged", "succeeded, almost monotonic", "Fig. 36"),
    ("corrected", "large-misalignment", "current"): (
        "joint_limit",
        "'has not been able to converge ... the robot has reached a joint limit'",
        "Section 9",
    ),
    ("points", "large-misalignment", "constant"): ("diverged", "'has diverged as expected'", "Section 9"),
}


def agrees(expected: str | None, reason: str) -> bool | None:
    """Whether our end reason matches the paper's outcome (failures of any kind count as one).

    Args:
        expected: the paper's outcome (``converged``, ``diverged``, ``joint_limit``) or None.
        reason: our run's end reason.
    Returns:
        True/False, or None when the paper says nothing.
    """
    if expected is None:
        return None
    return expected == reason or (expected in FAILURES and reason in FAILURES)
