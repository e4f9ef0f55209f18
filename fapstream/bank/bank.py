"""The expression bank: neutral + K key expressions with one topology, an FP map, FAPU and the four
solving regions: everything a solve and a render need, in one versioned ``.npz`` file. Other region
layouts (:mod:`.layouts`) are computed from it on demand: :meth:`Bank.with_layout`.

A bank entry is a displacement from the neutral face. A solution is a weight vector over the K
entries (one per region, blended by the soft region weights); the mesh is formed only when needed.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import BankError, ConfigError
from ..face.rig import Rig
from ..mpeg4.fapu import Fapu, fapu_from_points
from ..util.atomic import atomic_path
from ..util.text import has_control, short_repr, shorten
from .recipes import RIG, Recipes, check_resolvable, load_recipes, resolve
from .regions import REGION_NAMES, region_weights

FORMAT = "fapstream-bank"
FORMAT_VERSION = 1


@dataclass
class Bank:
    """An expression bank. V vertices, T triangles, K entries, P feature points, R regions."""

    name: str
    neutral: np.ndarray  # (V, 3) float64, model units
    faces: np.ndarray  # (T, 3) int32
    labels: tuple[str, ...]  # (K,)
    disp: np.ndarray  # (K, V, 3) float32: entry displacements from neutral, model units
    fp_ids: tuple[str, ...]  # (P,)
    fp_vertex: np.ndarray  # (P,) int64: vertex of each FP
    fapu: Fapu
    regions: np.ndarray  # (V, R) float32, rows sum to 1
    region_names: tuple[str, ...] = REGION_NAMES
    face_part: np.ndarray | None = None  # (T,) int16 index into part_names
    part_names: tuple[str, ...] = ("skin",)
    eye_vertices: dict[str, np.ndarray] = field(default_factory=dict)  # "L"/"R" -> vertex indices
    eye_centres: dict[str, np.ndarray] = field(default_factory=dict)  # "L"/"R" -> (3,)
    pivot: np.ndarray | None = None  # (3,) head rotation centre
    skin_vertices: np.ndarray | None = None  # vertex indices where errors are measured
    follow: np.ndarray | None = None  # (V,) share of a head turn each vertex follows, from the rig (None: neck rule)
    select: dict[str, np.ndarray] = field(default_factory=dict)  # "expression:1".."viseme:14" -> (K,) weights
    recipes: dict[str, dict[str, float]] = field(default_factory=dict)  # label -> {rig target: weight}
    units: str = "cm"
    meta: dict = field(default_factory=dict)

    # -- sizes and derived arrays -------------------------------------------------------------------
    @property
    def K(self) -> int:
        """Number of bank entries."""
        return len(self.labels)

    @property
    def V(self) -> int:
        """Number of vertices."""
        return int(self.neutral.shape[0])

    @property
    def P(self) -> int:
        """Number of feature points."""
        return len(self.fp_ids)

    @property
    def fp_disp(self) -> np.ndarray:
        """(K, P, 3) float64: each entry's FP displacements (the rows every solver fits)."""
        cached = self.__dict__.get("_fp_disp")
        if cached is None:
            cached = self.disp[:, self.fp_vertex].astype(np.float64)
            self.__dict__["_fp_disp"] = cached
        return cached

    @property
    def fp_neutral(self) -> np.ndarray:
        """(P, 3) neutral FP positions."""
        return self.neutral[self.fp_vertex]

    @property
    def fp_regions(self) -> np.ndarray:
        """(P, R) region weights at the FPs."""
        return self.regions[self.fp_vertex].astype(np.float64)

    @property
    def layout(self) -> str:
        """Name of the region layout held in ``regions`` (:mod:`.layouts`; ``4``, the quadrants, unless made by
        :meth:`with_layout`)."""
        return str(self.meta.get("layout", "4"))

    def with_layout(self, name: str) -> "Bank":
        """This bank with region layout ``name`` in ``regions``/``region_names`` (arrays shared; computed once,
        then cached on this bank). Solutions with R > 1 blend with the layout of the bank they are given to."""
        name = str(name)
        if name == self.layout:
            return self
        views = self.__dict__.setdefault("_layout_views", {self.layout: self})
        if name not in views:
            import dataclasses

            data = self.layout_data(name)
            view = dataclasses.replace(self, regions=data.weights, region_names=data.names,
                                       meta={**self.meta, "layout": name})
            view.__dict__["_layout_views"] = views  # every view of this bank shares the layouts computed so far
            view.__dict__["_layout_data"] = self.__dict__["_layout_data"]
            views[name] = view
        return views[name]

    def layout_data(self, name: str):
        """The :class:`~fapstream.bank.layouts.LayoutData` of layout ``name`` (weights, names, fit windows), cached."""
        from .layouts import layout_data

        cache = self.__dict__.setdefault("_layout_data", {})
        name = str(name)
        if name not in cache:
            cache[name] = layout_data(self, name)
        return cache[name]

    @property
    def head_pivot(self) -> np.ndarray:
        """(3,) the centre of head rotation (the rig's pivot, else the mesh centre)."""
        return np.asarray(self.pivot, float) if self.pivot is not None else self.neutral.mean(axis=0)

    @property
    def head_follow(self) -> np.ndarray:
        """(V,) share of a head rotation each vertex follows (1 on the head, easing to 0 down the neck; a face whose
        file says, its own: :attr:`follow`)."""
        if self.follow is not None:  # the face's own file says (an avatar's skin on its head bone)
            return self.follow
        cached = self.__dict__.get("_head_follow")
        if cached is None:
            from ..face.pose import neck_weights

            fp = dict(zip(self.fp_ids, self.fp_vertex, strict=True))
            chin = self.neutral[fp["2.1"]] if "2.1" in fp else None
            front = self.neutral[fp["9.3"]] if "9.3" in fp else None
            cached = neck_weights(self.neutral, self.head_pivot, self.fapu.ES0, chin, front)
            self.__dict__["_head_follow"] = cached
        return cached

    def fp_index(self, pid: str) -> int:
        """Row of an FP id in the FP arrays."""
        try:
            return self.fp_ids.index(pid)
        except ValueError:
            raise KeyError(f"bank {self.name!r} has no feature point {pid}") from None

    def label_index(self, label: str) -> int:
        """Index of a bank entry by label."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"bank {self.name!r} has no entry {label!r}") from None

    # -- meshes -------------------------------------------------------------------------------------
    def displacement(self, weights: np.ndarray, dtype=np.float64) -> np.ndarray:
        """(V, 3) displacement of a solution: weights (K,) or (1, K) for the whole face, (R, K) per region.

        Only entries with a non-zero weight are touched (solutions are sparse), and each entry's
        weight is first blended across the regions into one per-vertex factor, so a frame costs a
        few passes over the mesh rather than R * K. ``dtype=np.float32`` is the fast path renderers use
        (the blend runs in float32 or float64; any other dtype is blended in float64, then cast).
        """
        from .blend import blend_regions

        w = np.asarray(weights, np.float64)
        if w.ndim == 1:
            w = w[None]
        if w.ndim != 2 or w.shape[1] != self.K or (w.shape[0] > 1 and w.shape[0] != self.regions.shape[1]):
            raise ValueError(f"weights {w.shape}: expected (K,), (1, K) or (R, K) with K = {self.K} and the "
                             f"{self.regions.shape[1]} regions of layout {self.layout} (a solution of another layout "
                             "blends on bank.with_layout(name))")
        used = np.flatnonzero(np.any(w != 0, axis=0)).astype(np.int64, copy=False)
        out_type = np.dtype(dtype)
        run_type = out_type if out_type in (np.float32, np.float64) else np.dtype(np.float64)
        out = np.zeros((self.V, 3), run_type)
        if used.size:
            if w.shape[0] > 1:
                regions = np.ascontiguousarray(self.regions, np.float32)
            else:
                regions = self.__dict__.get("_one_region")
                if regions is None:
                    regions = self.__dict__["_one_region"] = np.ones((self.V, 1), np.float32)
            # the blend takes exactly these types (one compiled signature per precision)
            blend_regions(np.ascontiguousarray(self.disp, np.float32), regions, w.astype(run_type), used, out)
        return out if run_type == out_type else out.astype(out_type)

    def positions(self, weights: np.ndarray, dtype=np.float64) -> np.ndarray:
        """(V, 3) vertex positions of a solution (see :meth:`displacement`)."""
        return self.neutral.astype(dtype, copy=False) + self.displacement(weights, dtype)

    # -- file ---------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the bank as one versioned .npz (atomically)."""
        arrays = {
            "format": np.array(FORMAT), "format_version": np.array(FORMAT_VERSION),
            "name": np.array(self.name), "units": np.array(self.units),
            "neutral": self.neutral.astype(np.float64), "faces": self.faces.astype(np.int32),
            "labels": np.array(self.labels, dtype=str), "disp": self.disp.astype(np.float32),
            "fp_ids": np.array(self.fp_ids, dtype=str), "fp_vertex": self.fp_vertex.astype(np.int64),
            "fapu": np.array([self.fapu.ES0, self.fapu.IRISD0, self.fapu.ENS0, self.fapu.MNS0, self.fapu.MW0]),
            "regions": self.regions.astype(np.float32), "region_names": np.array(self.region_names, dtype=str),
            "face_part": (np.zeros(len(self.faces), np.int16) if self.face_part is None
                          else self.face_part).astype(np.int16),
            "part_names": np.array(self.part_names, dtype=str),
            "pivot": np.full(3, np.nan) if self.pivot is None else np.asarray(self.pivot, float),
            "skin_vertices": (np.arange(self.V) if self.skin_vertices is None
                              else np.asarray(self.skin_vertices, np.int64)),
            **({} if self.follow is None else {"head_follow": np.asarray(self.follow, np.float64)}),
            "select_keys": np.array(list(self.select), dtype=str),
            "select_weights": np.array([self.select[k] for k in self.select],
                                       np.float64).reshape(len(self.select), self.K),
            "json": np.array(self._json_member(os.fspath(path))),
        }
        for name, data in self.__dict__.get("_layout_data", {}).items():
            if name != self.layout:  # the bank's own layout is `regions`
                arrays[f"layout_{name}_weights"] = data.weights.astype(np.float32)
                arrays[f"layout_{name}_names"] = np.array(data.names, dtype=str)
                arrays[f"layout_{name}_fit"] = data.fit.astype(np.float64)
        for side in ("L", "R"):
            if side in self.eye_vertices:
                arrays[f"eye_vertices_{side}"] = np.asarray(self.eye_vertices[side], np.int64)
                arrays[f"eye_centre_{side}"] = np.asarray(self.eye_centres[side], float)
        target = os.fspath(path)
        if not target.endswith(".npz"):
            raise BankError(f"{target}: a bank file must end in .npz")
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

    def _json_member(self, target: str) -> str:
        """The ``json`` member: recipes and meta as strict JSON (a non-finite number would not load back)."""
        try:
            return json.dumps({"recipes": self.recipes, "meta": self.meta}, allow_nan=False)
        except (TypeError, ValueError, RecursionError) as e:
            raise BankError(f"{target}: the bank's recipes and metadata must be JSON values with finite numbers "
                            f"({shorten(str(e))})") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Bank":
        """Read a bank file, checking its format, version, members, dtypes and shapes before using any of it.

        The archive is untrusted: every member's header is checked against its real size before anything is
        decompressed (:mod:`fapstream.util.npzio`), and each problem is one BankError naming file and member."""
        from ..errors import FapstreamError
        from ..util.npzio import Npz

        path = os.fspath(path)
        if not os.path.isfile(path):
            raise BankError(f"{path}: no such bank file")
        try:
            with Npz(path, "bank file") as z:
                return cls._from_archive(z, path).check(path)
        except BankError:
            raise
        except FapstreamError as e:
            raise BankError(str(e).replace("not a readable .npz bank file", "not a readable bank file")) from None

    @classmethod
    def _from_archive(cls, z, path: str) -> "Bank":
        def text(name, ndim=0):
            a = z.array(name, kinds="U", ndim=ndim)
            return str(a) if ndim == 0 else tuple(str(x) for x in a)

        if "format" not in z or z.member("format").dtype.kind != "U" or text("format") != FORMAT:
            raise BankError(f"{path}: not a fapstream bank (no '{FORMAT}' marker)")
        version = int(z.array("format_version", kinds="iu", shape=()))
        if version != FORMAT_VERSION:
            raise BankError(f"{path}: bank format version {version}; this fapstream reads version "
                            f"{FORMAT_VERSION} (rebuild it with `fapplay bank build`)")
        try:
            extra = json.loads(text("json"), parse_constant=_refuse_constant, parse_float=_finite_float)
        except (ValueError, RecursionError) as e:  # RecursionError: nesting deeper than the decoder's stack
            raise z.error("json", f"is not valid JSON with finite numbers ({shorten(str(e))})") from None
        if not isinstance(extra, dict) or not isinstance(extra.get("recipes", {}), dict) \
                or not isinstance(extra.get("meta", {}), dict):
            raise z.error("json", "expected a JSON object with 'recipes' and 'meta' objects")
        neutral = z.array("neutral", kinds="f", shape=(None, 3), finite=True)
        V = len(neutral)
        labels = text("labels", 1)
        K = len(labels)
        fp_ids = text("fp_ids", 1)
        eyes, centres = {}, {}
        for s in ("L", "R"):
            if f"eye_vertices_{s}" in z:
                eyes[s] = z.array(f"eye_vertices_{s}", kinds="iu", ndim=1)
                centres[s] = z.array(f"eye_centre_{s}", kinds="f", shape=(3,), finite=True)
        keys = text("select_keys", 1)
        weights = z.array("select_weights", kinds="f", shape=(len(keys), K), finite=True)
        pivot = z.array("pivot", kinds="f", shape=(3,))
        region_names = text("region_names", 1)
        bank = cls(
            name=text("name"), neutral=neutral, faces=z.array("faces", kinds="iu", shape=(None, 3)),
            labels=labels, disp=z.array("disp", kinds="f", shape=(K, V, 3), finite=True),
            fp_ids=fp_ids, fp_vertex=z.array("fp_vertex", kinds="iu", shape=(len(fp_ids),)),
            fapu=Fapu(*(float(x) for x in z.array("fapu", kinds="f", shape=(5,), finite=True))),
            regions=z.array("regions", kinds="f", shape=(V, len(region_names)), finite=True),
            region_names=region_names, face_part=z.array("face_part", kinds="iu", ndim=1),
            part_names=text("part_names", 1), eye_vertices=eyes, eye_centres=centres,
            pivot=None if np.isnan(pivot).any() else pivot,
            skin_vertices=z.array("skin_vertices", kinds="iu", ndim=1),
            follow=z.array("head_follow", kinds="f", shape=(V,), finite=True) if "head_follow" in z else None,
            select={k: weights[i] for i, k in enumerate(keys)},
            recipes=extra.get("recipes", {}), units=text("units"), meta=extra.get("meta", {}),
        )
        from .layouts import LayoutData

        stored = {}  # region layouts computed when the bank was built: loaded rather than computed again
        for member in sorted(m for m in z.members if m.startswith("layout_") and m.endswith("_weights")):
            name = member[len("layout_"):-len("_weights")]
            names = text(f"layout_{name}_names", 1)
            if not names:
                raise z.error(f"layout_{name}_names", "a region layout needs at least one region, got none")
            weights = z.array(member, kinds="f", shape=(V, len(names)), finite=True).astype(np.float32)
            fit = z.array(f"layout_{name}_fit", kinds="f", shape=(len(fp_ids), len(names)), finite=True)
            for key, a in ((member, weights), (f"layout_{name}_fit", fit)):
                if len(names) and (a.min() < -1e-6 or not np.allclose(a.sum(axis=1), 1.0, atol=1e-3)):
                    raise z.error(key, "region weights must be non-negative with rows summing to 1")
            stored[name] = LayoutData(name, weights, names, fit.astype(np.float64))
        if stored:
            bank.__dict__["_layout_data"] = stored
        return bank

    def check(self, where: str | None = None) -> "Bank":
        """Validate shapes and values; raise BankError naming the problem."""
        w = where or f"bank {self.name!r}"
        V, K, P = self.V, self.K, self.P

        def need(ok, msg):
            if not ok:
                raise BankError(f"{w}: {msg}")

        need(self.neutral.shape == (V, 3) and V > 0, f"neutral must be (V, 3), got {self.neutral.shape}")
        need(self.faces.ndim == 2 and self.faces.shape[1] == 3, f"faces must be (T, 3), got {self.faces.shape}")
        need(self.faces.size == 0 or (self.faces.min() >= 0 and self.faces.max() < V), "face indices out of range")
        need(self.disp.shape == (K, V, 3), f"disp must be (K, V, 3) = ({K}, {V}, 3), got {self.disp.shape}")
        need(self.fp_vertex.shape == (P,), f"fp_vertex must be ({P},), got {self.fp_vertex.shape}")
        need(P == 0 or (self.fp_vertex.min() >= 0 and self.fp_vertex.max() < V), "FP vertex index out of range")
        need(self.regions.shape[0] == V and self.regions.shape[1] == len(self.region_names),
             f"regions must be (V, R) = ({V}, {len(self.region_names)}), got {self.regions.shape}")
        need(np.allclose(self.regions.sum(axis=1), 1.0, atol=1e-4), "region weights must sum to 1 at every vertex")
        need(np.isfinite(self.neutral).all() and np.isfinite(self.disp).all(), "non-finite coordinates")
        if self.face_part is not None:
            need(self.face_part.shape == (len(self.faces),), "face_part must be (T,)")
            need(self.face_part.size == 0
                 or (self.face_part.min() >= 0 and self.face_part.max() < len(self.part_names)),
                 "face_part names a part that part_names does not list")
        need(np.isfinite(self.regions).all(), "non-finite region weights")
        fapu = (self.fapu.ES0, self.fapu.IRISD0, self.fapu.ENS0, self.fapu.MNS0, self.fapu.MW0)
        need(all(np.isfinite(x) and x > 0 for x in fapu), f"FAPU distances must be finite and positive, got {fapu}")
        need(self.pivot is None or np.isfinite(self.pivot).all(), "non-finite head pivot")
        for side, idx in self.eye_vertices.items():
            need(idx.size == 0 or (idx.min() >= 0 and idx.max() < V), f"eye {side} vertex index out of range")
            need(np.isfinite(self.eye_centres[side]).all(), f"non-finite eye {side} centre")
        if self.follow is not None:
            f = np.asarray(self.follow)
            need(f.shape == (V,) and bool(np.isfinite(f).all()) and f.min() >= 0 and f.max() <= 1,
                 f"head_follow must be ({V},) shares in 0..1")
        if self.skin_vertices is not None:
            sv = np.asarray(self.skin_vertices)
            need(sv.size == 0 or (sv.min() >= 0 and sv.max() < V), "skin vertex index out of range")
        for k, v in self.select.items():
            need(v.shape == (K,), f"select[{shorten(k)}] must be ({K},)")
        for what, names in (("name", (self.name,)), ("units", (self.units,)), ("labels", self.labels),
                            ("fp_ids", self.fp_ids), ("region_names", self.region_names),
                            ("part_names", self.part_names), ("select keys", tuple(self.select))):
            bad = next((n for n in names if not isinstance(n, str) or has_control(n)), None)
            # names reach terminals, logs and glTF files: escape sequences in them would act on a terminal
            need(bad is None, f"{what} {short_repr(bad)}: expected printable text (no control characters)")
        return self


def build_bank(rig: Rig, recipes: Recipes | str | None = None, name: str | None = None) -> Bank:
    """Build a bank from a rig: key expressions from ``recipes``, or one entry per target (``"rig"``)."""
    rig.check()
    targets = rig.targets
    if not targets:
        raise BankError(f"rig {rig.name!r} has no shape targets to build a bank from")
    tnames = list(targets)
    tstack = None

    def target_matrix():
        nonlocal tstack
        if tstack is None:
            tstack = np.stack([targets[t] for t in tnames]).astype(np.float32)  # (N, V, 3)
        return tstack

    rig_bank = recipes is None or recipes == RIG
    # a rig bank still answers FAP 1/2: the default recipes, expressed over the bank's own entries
    rec = load_recipes("default") if rig_bank else recipes if isinstance(recipes, Recipes) else load_recipes(recipes)
    if rig_bank:
        labels = list(rig.rig_bank) if rig.rig_bank is not None else tnames
        disp = target_matrix()[[tnames.index(t) for t in labels]]
        recipe_map = {t: {t: 1.0} for t in labels}
    else:
        recipe_map = check_resolvable(rec, targets, rig.name)
        labels = list(recipe_map)
        W = np.array([[recipe_map[lab].get(t, 0.0) for t in tnames] for lab in labels], np.float32)  # (K, N)
        disp = (W @ target_matrix().reshape(len(tnames), -1)).reshape(len(labels), rig.n_vertices, 3)
    kind = "rig" if rig_bank else "keyexpr"
    select = _selection_weights(rec, labels, targets, rig_bank, disp)

    fp_ids = tuple(sorted(rig.fp, key=_fp_sort_key))
    fp_vertex = np.array([rig.fp[p] for p in fp_ids], np.int64)
    points = {p: rig.neutral[rig.fp[p]] for p in fp_ids}
    fapu = fapu_from_points(points)
    regions = region_weights(rig.neutral, points, fapu)
    bank = Bank(
        name=name or f"{rig.name}-{kind}", neutral=np.asarray(rig.neutral, np.float64),
        faces=np.asarray(rig.faces, np.int32), labels=tuple(labels), disp=np.ascontiguousarray(disp, np.float32),
        fp_ids=fp_ids, fp_vertex=fp_vertex, fapu=fapu, regions=regions, face_part=np.asarray(rig.face_part, np.int16),
        part_names=tuple(rig.part_names), eye_vertices={k: np.asarray(v) for k, v in rig.eye_vertices.items()},
        eye_centres={k: np.asarray(v, float) for k, v in rig.eye_centres.items()},
        pivot=None if rig.pivot is None else np.asarray(rig.pivot, float),
        skin_vertices=None if rig.skin_vertices is None else np.asarray(rig.skin_vertices),
        follow=None if rig.head_follow is None else np.asarray(rig.head_follow, np.float64),
        select=select, recipes=recipe_map, units=rig.units,
        meta={"rig": rig.name, "kind": kind, "recipes": RIG if rig_bank else rec.source,
              "rig_meta": _jsonable(rig.meta)},
    )
    bank.check()
    from .layouts import layout_names

    for layout in layout_names():  # computed once here, stored in the bank file (Bank.save)
        try:
            bank.layout_data(layout)
        except ConfigError:
            pass  # a face this layout does not fit (too few FPs or moving vertices): asking for it says why
    return bank


def _selection_weights(rec: Recipes, labels: list[str], targets, rig_bank: bool,
                       disp: np.ndarray) -> dict[str, np.ndarray]:
    """(K,) weights for each FAP 2 expression / FAP 1 viseme the recipes select.

    On a rig bank a selection uses targets directly where they are entries; a target that is not
    (a combination of others) is re-expressed over the entries by least squares on the whole mesh.
    """
    out = {}
    gram = None
    flat = disp.reshape(len(labels), -1)
    for key, sel in (("expression", rec.fap2), ("viseme", rec.fap1)):
        for num, label in sel.items():
            if rig_bank:
                r, _ = resolve(rec.expressions[label], targets)
                if not r:
                    continue
                w = np.array([r.get(t, 0.0) for t in labels])
                rest = {t: v for t, v in r.items() if t not in labels}
                if rest:
                    if gram is None:
                        gram = flat.astype(np.float64) @ flat.T.astype(np.float64)
                        gram[np.diag_indices_from(gram)] += 1e-9 * max(float(np.trace(gram)) / len(gram), 1e-300)
                    extra = sum(v * np.asarray(targets[t], np.float64).ravel() for t, v in rest.items())
                    w = w + np.linalg.solve(gram, flat.astype(np.float64) @ extra)
            elif label in labels:
                w = np.zeros(len(labels))
                w[labels.index(label)] = 1.0
            else:
                continue
            out[f"{key}:{num}"] = w
    return out


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a finite number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value):  # 1e999 overflows to inf: it could not be written back as JSON
        raise ValueError(f"{shorten(text)} overflows a float")
    return value


def _fp_sort_key(pid: str) -> tuple[int, int]:
    g, i = pid.split(".")
    return int(g), int(i)


def _jsonable(obj):
    try:
        json.dumps(obj)
        return obj
    except TypeError:
        return {k: str(v) for k, v in obj.items()} if isinstance(obj, dict) else str(obj)
