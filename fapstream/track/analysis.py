"""FaceMesh landmarks to MPEG-4 FAP values: the analysis half of the codec, for one face against its neutral.

A :class:`FapAnalyser` is made from the face's neutral landmarks (478, pixels as :class:`.facemesh.FaceMesh`
gives them). The neutral gives the FAPU (:func:`fapstream.mpeg4.fapu.fapu_from_points` on the mapped FPs of
:mod:`.fdp`) in the picture's own units, so FAP values do not depend on the video's size or the face's
distance. For each later frame (:meth:`FapAnalyser.values`):

1. **Head pose**: a similarity fit (rotation, scale, translation) of the skull's landmarks (:data:`.fdp.RIGID`)
   onto the neutral's. The rotation is FAPs 48-50 (pitch, yaw, roll, as the player turns the head:
   :func:`fapstream.face.pose.head_angles`); its inverse, with the scale (the face nearer or further), brings
   every landmark back into the neutral's frame, so what is left is the face's own motion.
   FaceMesh's landmarks do not keep the skull still while the face moves (its model moves them with a dropped
   jaw or raised brows) and read a head turned 20 degrees as pitched down by 2-4, so the fitted angles are
   corrected by a linear model of that bias (:data:`POSE_MODEL`, ``fapstream/data/track_pose.npz``): the
   angles' error as a function of the frame's expression (its linear FAP values from the uncorrected fit) and
   of the angles' squares and products (:func:`pose_features`), fitted by ``scripts/make_track_pose.py`` on
   FaceMesh run over the player's own renders of the sample streams and of seeded head turns, both built-in
   faces, the ridge chosen by leave-one-video-out. The corrected angles are the head FAPs; the rest of the
   frame is read with the fitted rotation, in which FaceMesh's landmarks of the face moved along with those of
   the skull (read with the corrected one, the jaw's thrust is lost: r 0.75-0.87 against the truth -> 0.1).
2. **Linear FAPs**: each mapped FP's displacement from the neutral along its FAP's axis, in its FAPU
   (:class:`fapstream.mpeg4.motion.MotionToFap`): jaw, lips, corners, lids (19-22), brows, cheeks, nose. Depth
   (``z``: jaw thrust, lip push) is FaceMesh's estimate from one picture, the least certain of the three.
3. **Gaze** (FAPs 23-26): each iris centre's offset from the middle of its eye's corners, against the neutral's
   offset, turned into angles on an eyeball of radius :data:`EYE_RADIUS_ES` x ES0 (the neutral looks ahead).
   Measured against the eye's own corners, a head pose that is slightly off does not read as a glance. Both eyes
   get one gaze (they move together), the mean of the two offsets weighted by each eye's width in the picture
   squared: an eye foreshortened by a head turn, whose iris the model places worst, counts less.

The fit's residual (the RMS distance of the band under the eyes, :data:`.fdp.BAND`, from the neutral's after the
fit, in ES0: the landmarks an expression moves least) says how well the pose explains the frame:
:meth:`FapAnalyser.values` returns it beside the values.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..errors import BankError, FapstreamError
from ..face.pose import head_angles
from ..mpeg4.faps import N_FAPS
from ..mpeg4.fapu import AU_RAD, Fapu, fapu_from_points
from ..mpeg4.motion import EYE_FAPS, HEAD_FAPS, THRUST_FAPS, MotionToFap
from .facemesh import INNER_LIPS, N_LANDMARKS, inter_ocular
from .fdp import BAND, EYES, LANDMARK_OF_FP, RIGID

# eyeball centre to iris centre over the eye separation: 12 mm of 63 mm in an adult, 0.14-0.18 on the two built-in
# faces; a gaze angle scales with its inverse
EYE_RADIUS_ES = 0.19
AXES = np.array([1.0, -1.0, -1.0])  # FaceMesh pixels (x right, y down, z away from the camera negative) to MPEG-4


POSE_MODEL = "track_pose.npz"  # in fapstream/data: the head-angle correction (scripts/make_track_pose.py)


def pose_features(angles_deg: np.ndarray, expression: np.ndarray) -> np.ndarray:
    """(F,) what the head-angle correction reads of a frame: its linear FAP values (``expression``, FAPU, as
    :class:`~fapstream.mpeg4.motion.MotionToFap` orders them) in units of 1024 (the FAPU's own distance), then
    the fitted (pitch, yaw, roll) in tens of degrees, their squares and their products. All 0 at the neutral."""
    q = np.asarray(angles_deg, float) / 10.0
    return np.concatenate([np.asarray(expression, float) / 1024.0,
                           q, q * q, [q[0] * q[1], q[0] * q[2], q[1] * q[2]]])


@functools.lru_cache(maxsize=1)
def pose_model() -> tuple[np.ndarray, tuple[int, ...]]:
    """(W (F, 3): features -> (pitch, yaw, roll) correction in degrees, the linear FAP numbers it was fitted
    for), from the package's data."""
    from importlib import resources

    with resources.files("fapstream").joinpath("data", POSE_MODEL).open("rb") as fh, np.load(fh) as z:
        return np.asarray(z["weights"], float), tuple(int(n) for n in z["faps"])


def face_axes(landmarks: np.ndarray) -> np.ndarray:
    """(478, 3) landmarks in MPEG-4 axes (x the subject's left, y up, z toward the camera), pixels."""
    return np.asarray(landmarks, float) * AXES


def mouth_opening(landmarks: np.ndarray) -> float:
    """The inner lips' distance (13-14) over the inter-ocular distance: 0 for a closed mouth."""
    p = np.asarray(landmarks, float)
    return float(np.linalg.norm(p[INNER_LIPS[0]] - p[INNER_LIPS[1]]) / max(inter_ocular(p), 1e-9))


@dataclass(frozen=True)
class Pose:
    """A frame's head pose against the neutral: ``rotation`` (3, 3) maps the neutral's axes onto the frame's
    (rows: ``frame - centre ~ scale * (neutral - neutral centre) @ rotation.T``)."""

    rotation: np.ndarray
    scale: float
    centre: np.ndarray  # (3,) the frame's skull centroid
    residual: float  # RMS distance of the band's landmarks after the fit, ES0


class FapAnalyser:
    """FAP values of one face's frames against its ``neutral`` landmarks (478, 3), FaceMesh pixels."""

    def __init__(self, neutral: np.ndarray, correct_pose: bool = True):
        neutral = np.asarray(neutral, float)
        if neutral.shape != (N_LANDMARKS, 3) or not np.isfinite(neutral).all():
            raise ValueError(f"neutral: expected ({N_LANDMARKS}, 3) finite landmarks, got {neutral.shape}")
        self.neutral = face_axes(neutral)
        self.fp_ids = tuple(LANDMARK_OF_FP)
        self._landmarks = np.array([LANDMARK_OF_FP[p] for p in self.fp_ids], np.intp)
        try:
            self.fapu: Fapu = fapu_from_points({p: self.neutral[i] for p, i in LANDMARK_OF_FP.items()})
        except BankError as e:
            raise FapstreamError(f"the neutral face: {e}") from None
        self.linear = MotionToFap(self.fp_ids, self.fapu, skip=THRUST_FAPS)
        self._rigid = np.array(RIGID, np.intp)
        self._rest_centre = self.neutral[self._rigid].mean(axis=0)
        self._rest = self.neutral[self._rigid] - self._rest_centre
        self._band = np.isin(self._rigid, BAND)
        self._eye_radius = EYE_RADIUS_ES * self.fapu.ES0
        self._iris_rest = {s: self._iris_offset(self.neutral, s) for s in EYES}
        self._pose_model = None
        if correct_pose:
            weights, faps = pose_model()
            if faps != tuple(self.linear.numbers.tolist()):
                raise FapstreamError(f"{POSE_MODEL}: fitted for other FAPs than the FDP map gives; make it again "
                                     "(scripts/make_track_pose.py)")
            self._pose_model = weights
        # which FAPs a frame carries: the linear ones the map reaches, the head and the eyeballs
        self.numbers = np.array(sorted({*self.linear.numbers.tolist(), *HEAD_FAPS, *(n for e in EYE_FAPS for n in e)}),
                                np.intp)

    @staticmethod
    def _iris_offset(face: np.ndarray, side: str) -> np.ndarray:
        iris, outer, inner = EYES[side]
        return face[iris] - (face[outer] + face[inner]) / 2

    def pose(self, face: np.ndarray) -> Pose:
        """The head pose of a frame's landmarks in MPEG-4 axes (:func:`face_axes`): a similarity fit of the skull's
        landmarks onto the neutral's (Umeyama)."""
        P = face[self._rigid]
        c = P.mean(axis=0)
        B = P - c
        U, S, Vt = np.linalg.svd(self._rest.T @ B)
        d = np.sign(np.linalg.det(U @ Vt))
        D = np.diag([1.0, 1.0, d])
        R = (U @ D @ Vt).T
        scale = float(np.trace(np.diag(S) @ D) / np.einsum("ij,ij->", self._rest, self._rest))
        fitted = scale * self._rest @ R.T
        miss = np.sum((B - fitted)[self._band] ** 2, axis=1)
        residual = float(np.sqrt(np.mean(miss)) / (scale * self.fapu.ES0))
        return Pose(R, scale, c, residual)

    def linear_values(self, face: np.ndarray, pose: Pose, rotation: np.ndarray) -> np.ndarray:
        """The linear FAP values (FAPU, in :attr:`linear`'s order) of a frame (MPEG-4 axes) read with ``rotation``
        about ``pose``'s centre and scale: what the head-angle correction's features are made of."""
        local = (face[self._landmarks] - pose.centre) @ rotation / pose.scale + self._rest_centre
        return self.linear.values(local - self.neutral[self._landmarks])

    def values(self, landmarks: np.ndarray) -> tuple[np.ndarray, float]:
        """((68,) FAP values in FAPU, unrounded, NaN for the FAPs the analysis does not give; the pose fit's
        residual in ES0) of one frame's landmarks (478, 3), FaceMesh pixels."""
        face = face_axes(landmarks)
        pose = self.pose(face)
        linear = self.linear_values(face, pose, pose.rotation)
        angles = head_angles(pose.rotation)
        if self._pose_model is not None:
            angles = angles + np.radians(pose_features(np.degrees(angles), linear) @ self._pose_model)
        # the frame in the neutral's frame: head motion and distance removed (by the fit: FaceMesh moves the skull's
        # landmarks with the face, and the face's own landmarks with them, so the expression reads truest there)
        local = (face - pose.centre) @ pose.rotation / pose.scale + self._rest_centre
        out = np.full(N_FAPS, np.nan)
        out[self.linear.numbers - 1] = linear
        out[np.array(HEAD_FAPS) - 1] = angles / AU_RAD
        # the eyes move together: one gaze from both, the eye seen wider (the one the head turns toward) counting more
        v, weight = np.zeros(3), 0.0
        for side, (_, outer, inner) in EYES.items():
            w = float(np.sum((face[outer, :2] - face[inner, :2]) ** 2))
            v += w * (self._iris_offset(local, side) - self._iris_rest[side])
            weight += w
        v = v / max(weight, 1e-12) + (0.0, 0.0, self._eye_radius)
        for yaw_fap, pitch_fap in EYE_FAPS:
            out[yaw_fap - 1] = np.arctan2(v[0], v[2]) / AU_RAD
            out[pitch_fap - 1] = np.arctan2(-v[1], np.hypot(v[0], v[2])) / AU_RAD
        return out, pose.residual
