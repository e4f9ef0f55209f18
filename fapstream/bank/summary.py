"""Plain-data descriptions of banks (what ``fapplay bank info`` prints)."""

from __future__ import annotations

from .bank import Bank


def bank_summary(bank: Bank) -> dict:
    """The stable JSON form of a bank's description.

    Keys: ``name``, ``kind``, ``vertices``, ``faces``, ``labels``, ``fp`` ({"2.1": vertex, ...}),
    ``fapu`` ({"ES0": ..., ...} in model units, before dividing by 1024), ``units``, ``regions``,
    ``parts``, ``fap2``/``fap1`` (selection number -> labels with weights).
    """
    def selection(prefix):
        out = {}
        for key, w in bank.select.items():
            kind, _, num = key.partition(":")
            if kind == prefix:
                out[num] = {bank.labels[i]: round(float(w[i]), 6) for i in w.nonzero()[0]}
        return dict(sorted(out.items(), key=lambda kv: int(kv[0])))

    return {
        "name": bank.name,
        "kind": bank.meta.get("kind", "unknown"),
        "vertices": bank.V,
        "faces": int(len(bank.faces)),
        "labels": list(bank.labels),
        "fp": {p: int(v) for p, v in zip(bank.fp_ids, bank.fp_vertex, strict=True)},
        "fapu": bank.fapu.as_dict(),
        "units": bank.units,
        "regions": list(bank.region_names),
        "parts": list(bank.part_names),
        "fap2": selection("expression"),
        "fap1": selection("viseme"),
        "rig": bank.meta.get("rig"),
    }
