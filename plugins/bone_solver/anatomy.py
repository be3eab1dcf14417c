"""The hand–finger–arm bone model built from `anatomy.toml` (sources cited there).

An `ArmModel` is one arm from the shoulder to the fingertips as plain arrays: joints in
parent-before-child order with their zero-pose offsets (mm, keyboard frame), each joint's
revolute degrees of freedom (axes in the joint's zero-pose frame), the coupling of DIP to
PIP, joint ranges, segment masses and centres of mass, strength references, the relaxed
posture and the posture scales. The right arm is described in the file; the left arm is
its mirror image through the body's mid-plane, so both arms share angles and ranges.

Free coordinates `q` (what the optimiser moves) map to joint angles `theta` (one per
revolute axis) by `theta = theta_scale * q[theta_src]`: identity except the DIP, which
follows the PIP.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.errors import InputError

from .small_linalg import norm

ANATOMY_FILE = Path(__file__).with_name("anatomy.toml")
FINGERS = ("THUMB", "INDEX", "MIDDLE", "RING", "LITTLE")  # finger 1..5
_FINGER_KEYS = ("thumb", "index", "middle", "ring", "little")


@dataclass(eq=False)
class ArmModel:
    side: str                       # "R" or "L"
    names: list[str]                # joint names, e.g. R_Shoulder, R_Index_PIP, R_Index_Tip
    parents: np.ndarray             # (J,) -1 for the shoulder
    offsets: np.ndarray             # (J, 3) zero-pose offset from the parent (shoulder: world position)
    dof_start: np.ndarray           # (J,) first theta index of each joint
    dof_count: np.ndarray           # (J,)
    dof_axis: np.ndarray            # (T, 3) unit axis in the joint's frame
    dof_joint: np.ndarray           # (T,)
    dof_names: list[str]            # (T,)
    theta_src: np.ndarray           # (T,) q index driving each theta
    theta_scale: np.ndarray         # (T,)
    q_names: list[str]              # (Q,)
    lo: np.ndarray                  # (Q,) radians
    hi: np.ndarray                  # (Q,)
    relaxed: np.ndarray             # (Q,)
    posture_scale: np.ndarray       # (Q,) radians
    strength: np.ndarray            # (T,) N m
    seg_mass: np.ndarray            # (J,) kg of the segment moved by each joint
    seg_com: np.ndarray             # (J, 3) its centre of mass in the joint frame (mm)
    radius: np.ndarray              # (J,) mm, bone radius from the parent (drawing, occlusion)
    kind: list[str]                 # (J,) shoulder / elbow / forearm / wrist / mcp / pip / dip / cmc / ip / tip
    tips: np.ndarray                # (5,) joint index of each fingertip, thumb..little
    finger_q: list[np.ndarray]      # per finger: q indices of its flexion chain (lift/press)
    finger_all_q: list[np.ndarray]  # per finger: all its q indices
    arm_q: np.ndarray               # q indices of shoulder..wrist
    anc: np.ndarray                 # (J, J) bool: anc[i, j] = i is j or an ancestor of j
    hand_length: float
    hand_breadth: float
    reach_mm: float                 # shoulder to fingertip, fully stretched
    meta: dict = field(default_factory=dict)

    @property
    def n_q(self) -> int:
        return len(self.q_names)

    @property
    def n_theta(self) -> int:
        return len(self.dof_names)

    @property
    def shoulder(self) -> np.ndarray:
        return self.offsets[0].copy()

    def theta(self, q: np.ndarray) -> np.ndarray:
        """Joint angles from free coordinates (works on a batch: ... × Q)."""
        return np.asarray(q)[..., self.theta_src] * self.theta_scale

    def index(self, name: str) -> int:
        return self.names.index(name)


def load_anatomy(path: str | Path | None = None) -> dict:
    p = Path(path) if path else ANATOMY_FILE
    if not p.is_file():
        raise InputError(p, "no such anatomy file")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(p, f"not valid TOML ({exc})") from None


def presets(path: str | Path | None = None) -> list[str]:
    return list(load_anatomy(path)["presets"])


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / norm(v)


def _perp(v, d) -> np.ndarray:
    v = np.asarray(v, float)
    return _unit(v - d * float(np.sum(v * d)))


def build_arm(side: str = "R", preset: str = "medium", anatomy: dict | None = None,
              hand_length: float | None = None, hand_breadth: float | None = None) -> ArmModel:
    """One arm scaled to a hand-size preset (or an explicit hand length/breadth in mm)."""
    a = anatomy or load_anatomy()
    if preset not in a["presets"]:
        raise InputError(ANATOMY_FILE, f"unknown hand-size preset '{preset}' "
                                       f"(one of {', '.join(a['presets'])})")
    pr = a["presets"][preset]
    HL = float(hand_length or pr["hand_length"])
    HB = float(hand_breadth or pr["hand_breadth"])
    body_mass = float(pr["body_mass"])
    st = a["stature"]
    H = HL / st["hand_fraction"]
    L_ua, L_fa = st["upper_arm"] * H, st["forearm"] * H
    sc = H / 1750.0
    seat = a["seat"]
    hand = a["hand"]
    rng = a["range"]
    rel = a["relaxed"]
    mass = a["mass"]
    rad = hand["radius"]
    ps = a["posture_scale"]
    strength = a["strength"]
    kappa = float(hand["dip_pip_coupling"])
    mirror = side == "L"
    sx = -1.0 if mirror else 1.0

    names, parents, offsets, kinds, radii = [], [], [], [], []
    masses, coms = [], []
    joint_dofs: list[list[tuple[str, np.ndarray]]] = []
    q_info: list[tuple[str, float, float, float, float]] = []  # name, lo, hi, relaxed, scale
    theta_src: list[int] = []
    theta_scale: list[float] = []
    strengths: list[float] = []

    def add_joint(name, parent, offset, kind, radius, m=0.0, com=(0.0, 0.0, 0.0)):
        names.append(f"{side}_{name}")
        parents.append(parent)
        offsets.append(np.asarray(offset, float))
        kinds.append(kind)
        radii.append(radius)
        masses.append(m)
        coms.append(np.asarray(com, float))
        joint_dofs.append([])
        return len(names) - 1

    def add_dof(j, dof_name, axis, lo, hi, relaxed, scale, strength_nm, couple_to=None, k=1.0):
        joint_dofs[j].append((dof_name, _unit(axis)))
        strengths.append(strength_nm)
        if couple_to is None:
            q_info.append((f"{side}_{dof_name}", np.radians(lo), np.radians(hi),
                           np.radians(relaxed), np.radians(scale)))
            theta_src.append(len(q_info) - 1)
            theta_scale.append(1.0)
        else:
            theta_src.append(couple_to)
            theta_scale.append(k)
        return len(q_info) - 1

    m_ua = mass["upper_arm"]["mass"] * body_mass
    m_fa = mass["forearm"]["mass"] * body_mass
    m_hand = mass["hand"]["mass"] * body_mass
    rho = mass["tissue_density_kg_mm3"]

    shoulder = np.array([seat["mid_x"] + sx * st["shoulder_half_width"] * H,
                         seat["shoulder_y"] * sc, seat["shoulder_z"] * sc])
    js = add_joint("Shoulder", -1, shoulder, "shoulder", rad["upper_arm"], m_ua,
                   (0, 0, -mass["upper_arm"]["com"] * L_ua))
    add_dof(js, "Shoulder_Flexion", (1, 0, 0), *rng["shoulder_flexion"], rel["shoulder_flexion"],
            ps["shoulder"], strength["shoulder"])
    add_dof(js, "Shoulder_Abduction", (0, -1, 0), *rng["shoulder_abduction"],
            rel["shoulder_abduction"], ps["shoulder"], strength["shoulder"])
    add_dof(js, "Shoulder_Rotation", (0, 0, 1), *rng["shoulder_rotation"],
            rel["shoulder_rotation"], ps["shoulder"], strength["shoulder"])
    # The forearm's mass sits in two halves: proximal half on the elbow, distal on the twist.
    com_fa = mass["forearm"]["com"] * L_fa
    je = add_joint("Elbow", js, (0, 0, -L_ua), "elbow", rad["forearm"], m_fa * 0.5,
                   (0, 0, -min(com_fa, 0.5 * L_fa) * 0.5))
    add_dof(je, "Elbow_Flexion", (1, 0, 0), *rng["elbow_flexion"], rel["elbow_flexion"],
            ps["elbow"], strength["elbow"])
    jf = add_joint("Forearm", je, (0, 0, -0.5 * L_fa), "forearm", rad["forearm"], m_fa * 0.5,
                   (0, 0, -(com_fa - 0.25 * L_fa) if com_fa > 0.25 * L_fa else -0.25 * L_fa))
    add_dof(jf, "Forearm_Pronation", (0, 0, 1), *rng["forearm_pronation"],
            rel["forearm_pronation"], ps["forearm"], strength["forearm"])

    # Phalanx cylinder masses; the palm gets the rest of the hand's mass.
    finger_masses = {}
    for fk in _FINGER_KEYS:
        lengths = np.array(hand[fk]) * HL
        phal = lengths[1:]
        finger_masses[fk] = rho * np.pi * rad[fk] ** 2 * phal
    m_palm = max(m_hand - sum(v.sum() for v in finger_masses.values()), 0.3 * m_hand)
    jw = add_joint("Wrist", jf, (0, 0, -0.5 * L_fa), "wrist", rad["wrist"], m_palm,
                   (0, 0, -0.45 * HL))
    add_dof(jw, "Wrist_Flexion", (0, 1, 0), *rng["wrist_flexion"], rel["wrist_flexion"],
            ps["wrist"], strength["wrist"])
    add_dof(jw, "Wrist_Deviation", (1, 0, 0), *rng["wrist_deviation"], rel["wrist_deviation"],
            ps["wrist"], strength["wrist"])
    n_arm_q = len(q_info)

    tips = [0] * 5
    finger_q: list[list[int]] = [[] for _ in range(5)]
    finger_all_q: list[list[int]] = [[] for _ in range(5)]

    # Thumb: CMC (two oblique axes), MCP, IP.
    th = hand["thumb_cmc"]
    d = _unit(np.array([-hand["thumb_direction"][0], hand["thumb_direction"][1],
                        -hand["thumb_direction"][2]]))
    ax_abd = np.cross(d, _perp((-1, 0, 0), d))       # palmar abduction: away from the palm
    ax_flex = np.cross(d, _perp((0, -1, 0), d))      # flexion: across the palm (ulnar)
    ax_mcp = np.cross(d, _perp(_unit((-0.7, -0.7, 0.0)), d))
    L = np.array(hand["thumb"]) * HL
    mth = finger_masses["thumb"]
    q0 = len(q_info)
    jc = add_joint("Thumb_CMC", jw, (-th["palmar_mm"], th["radial"] * HB, -th["distal"] * HL),
                   "cmc", rad["palm"], 0.0)
    add_dof(jc, "Thumb_CMC_Flexion", ax_flex, *rng["thumb_cmc_flexion"], rel["thumb_cmc_flexion"],
            ps["thumb"], strength["thumb"])
    add_dof(jc, "Thumb_CMC_Abduction", ax_abd, *rng["thumb_cmc_abduction"],
            rel["thumb_cmc_abduction"], ps["thumb"], strength["thumb"])
    jm = add_joint("Thumb_MCP", jc, L[0] * d, "mcp", rad["thumb"], mth[0], 0.5 * L[1] * d)
    add_dof(jm, "Thumb_MCP_Flexion", ax_mcp, *rng["thumb_mcp_flexion"], rel["thumb_mcp_flexion"],
            ps["thumb"], strength["thumb"] * 0.6)
    ji = add_joint("Thumb_IP", jm, L[1] * d, "ip", rad["thumb"], mth[1], 0.5 * L[2] * d)
    add_dof(ji, "Thumb_IP_Flexion", ax_mcp, *rng["thumb_ip_flexion"], rel["thumb_ip_flexion"],
            ps["thumb"], strength["thumb"] * 0.4)
    tips[0] = add_joint("Thumb_Tip", ji, L[2] * d, "tip", rad["thumb"] * 0.8)
    finger_q[0] = list(range(q0, len(q_info)))
    finger_all_q[0] = list(range(q0, len(q_info)))

    for fi, fk in enumerate(_FINGER_KEYS[1:], start=1):
        L = np.array(hand[fk]) * HL
        mf = finger_masses[fk]
        title = fk.capitalize()
        mcp_off = (-hand["mcp_palmar_mm"][fk], hand["mcp_across"][fk] * HB,
                   -(hand["wrist_to_cmc"] + hand[fk][0]) * HL)
        q0 = len(q_info)
        jm = add_joint(f"{title}_MCP", jw, mcp_off, "mcp", rad[fk], mf[0], (0, 0, -0.5 * L[1]))
        spread = rng["mcp_spread"][fk]
        add_dof(jm, f"{title}_MCP_Spread", (1, 0, 0), *spread, rel["mcp_spread"], ps["spread"],
                strength["finger_mcp"])
        iq = add_dof(jm, f"{title}_MCP_Flexion", (0, 1, 0), *rng["mcp_flexion"], rel["mcp_flexion"],
                     ps["finger"], strength["finger_mcp"])
        jp = add_joint(f"{title}_PIP", jm, (0, 0, -L[1]), "pip", rad[fk], mf[1], (0, 0, -0.5 * L[2]))
        ip = add_dof(jp, f"{title}_PIP_Flexion", (0, 1, 0), *rng["pip_flexion"], rel["pip_flexion"],
                     ps["finger"], strength["finger_pip"])
        jd = add_joint(f"{title}_DIP", jp, (0, 0, -L[2]), "dip", rad[fk] * 0.95, mf[2],
                       (0, 0, -0.5 * L[3]))
        add_dof(jd, f"{title}_DIP_Flexion", (0, 1, 0), 0, 0, 0, 1, strength["finger_pip"] * 0.6,
                couple_to=ip, k=kappa)
        tips[fi] = add_joint(f"{title}_Tip", jd, (0, 0, -L[3]), "tip", rad[fk] * 0.8)
        finger_q[fi] = [iq, ip]
        finger_all_q[fi] = list(range(q0, len(q_info)))

    # assemble
    J = len(names)
    dof_start, dof_count, axes, dof_joint, dof_names = [], [], [], [], []
    for j, dl in enumerate(joint_dofs):
        dof_start.append(len(axes))
        dof_count.append(len(dl))
        for nm, ax in dl:
            axes.append(ax)
            dof_joint.append(j)
            dof_names.append(f"{side}_{nm}")
    offsets = np.array(offsets)
    coms = np.array(coms)
    axes = np.array(axes)
    if mirror:  # reflection x -> -x: positions flip x, axial vectors flip y and z
        offsets[1:, 0] *= -1.0
        coms[:, 0] *= -1.0
        axes[:, 1] *= -1.0
        axes[:, 2] *= -1.0
    parents = np.array(parents)
    anc = np.zeros((J, J), dtype=bool)
    for j in range(J):
        k = j
        while k >= 0:
            anc[k, j] = True
            k = parents[k]
    qn, lo, hi, relax, scale = zip(*q_info)
    reach = L_ua + L_fa + (hand["wrist_to_cmc"] + sum(hand["middle"])) * HL
    return ArmModel(
        side=side, names=names, parents=parents, offsets=offsets,
        dof_start=np.array(dof_start), dof_count=np.array(dof_count), dof_axis=axes,
        dof_joint=np.array(dof_joint), dof_names=dof_names,
        theta_src=np.array(theta_src), theta_scale=np.array(theta_scale),
        q_names=list(qn), lo=np.array(lo), hi=np.array(hi), relaxed=np.array(relax),
        posture_scale=np.array(scale), strength=np.array(strengths),
        seg_mass=np.array(masses), seg_com=coms, radius=np.array(radii, float), kind=kinds,
        tips=np.array(tips), finger_q=[np.array(f) for f in finger_q],
        finger_all_q=[np.array(f) for f in finger_all_q], arm_q=np.arange(n_arm_q),
        anc=anc, hand_length=HL, hand_breadth=HB, reach_mm=float(reach),
        meta={"preset": preset, "stature_mm": H, "upper_arm_mm": L_ua, "forearm_mm": L_fa,
              "body_mass_kg": body_mass})
