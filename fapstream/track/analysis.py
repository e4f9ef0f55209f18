"""FaceMesh landmarks to MPEG-4 FAP values: the analysis half of the codec, for one face against its neutral.

A :class:`FapAnalyser` is made from the face's neutral landmarks (478, pixels as :class:`.facemesh.FaceMesh`
gives them). The neutral gives the FAPU (:func:`fapstream.mpeg4.fapu.fapu_from_points` on the mapped FPs of
:mod:`.fdp`) in the picture's own units, so FAP values do not depend on the video's size or the face's
distance. For each later frame (:meth:`FapAnalyser.values`):

1. **Head pose**: a similarity fit (rotation, scale, translation) of the skull's landmarks (:data:`.fdp.RIGID`)
   onto the neutral's. The rotation is FAPs 48-50 (pitch, yaw, roll, as the player turns the head:
   :func:`fapstream.face.pose.head_angles`); its inverse, with the scale (the face nearer or further), brings
   every landmark back into the neutral's frame, so what is left is the face's own motion.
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

    def __init__(self, neutral: np.ndarray):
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

    def values(self, landmarks: np.ndarray) -> tuple[np.ndarray, float]:
        """((68,) FAP values in FAPU, unrounded, NaN for the FAPs the analysis does not give; the pose fit's
        residual in ES0) of one frame's landmarks (478, 3), FaceMesh pixels."""
        face = face_axes(landmarks)
        pose = self.pose(face)
        # the frame in the neutral's frame: head motion and distance removed
        local = (face - pose.centre) @ pose.rotation / pose.scale + self._rest_centre
        out = np.full(N_FAPS, np.nan)
        disp = local[self._landmarks] - self.neutral[self._landmarks]
        out[self.linear.numbers - 1] = self.linear.values(disp)
        out[np.array(HEAD_FAPS) - 1] = head_angles(pose.rotation) / AU_RAD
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
