"""``fapplay bank build|info|preview|export``: build, inspect, preview and export (glTF) expression banks."""

from __future__ import annotations

import argparse
import json

from ..errors import ConfigError
from ..render.gl import CHOICES as GL_CHOICES
from .common import BANK_HELP, Parser, add_verbosity, flag, load_bank, print_summary


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``bank`` parser and its four actions."""
    p = sub.add_parser("bank", help="build, inspect, preview and export expression banks",
                       description="Build, inspect, preview and export (glTF) expression banks.",
                       epilog="examples:\n  fapplay bank build --rig default -o head.npz\n"
                              "  fapplay bank build --rig ict:../ICT-FaceKit/FaceXModel --recipes rig -o ict_rig.npz\n"
                              "  fapplay bank info head.npz --json\n  fapplay bank preview default -o sheet.png\n"
                              "  fapplay bank preview avatar.glb -o fps.png --fps\n"
                              "  fapplay bank build --rig avatar.vrm --fp-map fp.yaml -o avatar.npz\n"
                              "  fapplay bank export default -o face.glb",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="bank_command", metavar="ACTION", required=True, parser_class=Parser)
    b = bsub.add_parser("build", help="build a bank from a rig and recipes")
    b.add_argument("--rig", default="default",
                   help="default, ict (ICT-FaceKit, shipped), ict:PATH (another ICT-FaceKit copy) or dir:PATH "
                        "(a folder of meshes with one topology and fp.yaml)")
    b.add_argument("--recipes", default=None, help="recipe YAML, 'default', or 'rig' for one entry per shape "
                   "target (default: 'default' for default/ict rigs, 'rig' for dir: rigs)")
    b.add_argument("-o", "--output", required=True, help="bank file to write (.npz)")
    _fp_flags(b)
    add_verbosity(b)
    i = bsub.add_parser("info", help="describe a bank")
    i.add_argument("bank", help=BANK_HELP)
    i.add_argument("--json", action="store_true",
                   help="print JSON (stable keys: vertices, faces, labels, fp, fapu, ...)")
    _fp_flags(i)
    add_verbosity(i)
    v = bsub.add_parser("preview", help="render a labelled contact sheet of every bank entry (or, with --regions, "
                        "the region layouts)")
    v.add_argument("bank", help=BANK_HELP)
    v.add_argument("-o", "--output", required=True, help="PNG to write")
    v.add_argument("--cell", default="256x320", help="size of one cell, WxH (multiples of 16; default 256x320)")
    v.add_argument("--columns", type=int, default=8, help="cells per row (default 8)")
    v.add_argument("--yaw", type=float, default=0.0, help="camera yaw in degrees (35 for a 3/4 view)")
    v.add_argument("--gl", default="auto", choices=GL_CHOICES, help="OpenGL platform")
    v.add_argument("--regions", nargs="?", const="all", default=None, metavar="LAYOUTS",
                   help="draw the region layouts on the neutral face instead (all, or a comma list of 4, 8, learned; "
                        "what --solver-option regions=... picks)")
    v.add_argument("--fps", action="store_true", help="draw the feature points, labelled and coloured by where "
                   "each came from, on a frontal and a 3/4 view of the neutral face instead")
    _fp_flags(v)
    add_verbosity(v)
    from ..gltf.targets import LAYOUTS, SPLIT

    e = bsub.add_parser("export", help="write a bank as a static glTF 2.0 asset (morph targets and joints)",
                        description="Write a bank as a glTF 2.0 asset for artists and engines: the neutral mesh with "
                                    "per-part materials, the bank entries as named morph targets and the head and eyes "
                                    "as a skin; no animation (a clip's animation plays on it by target name).")
    e.add_argument("bank", help=BANK_HELP)
    e.add_argument("-o", "--output", required=True, help="asset to write (.glb, or .gltf with a .bin beside it)")
    e.add_argument("--targets", default=SPLIT, choices=LAYOUTS,
                   help="split: one target per entry and face region (what region solvers animate; the default); "
                        "whole: one per entry (for artists; plays whole-face solutions only)")
    e.add_argument("--regions", default="auto", metavar="LAYOUT",
                   help="the region layout split targets use: auto (what the default solver plays on this bank, so "
                        "its clips play on the export), or a layout name (4, 6, 8, learned), as "
                        "--solver-option regions")
    add_verbosity(e)
    return p


def _fp_flags(p: argparse.ArgumentParser) -> None:
    """The flags that say how an avatar's FPs are placed."""
    p.add_argument("--fp-map", default=None, metavar="FILE.yaml",
                   help="an avatar's FPs to use over the ones found (an fp: mapping of FDP id to vertex index, "
                        "'\"2.4\": 1234')")
    p.add_argument("--landmarks", action="store_true",
                   help="also run MediaPipe FaceMesh on a frontal render of an avatar (the track extra): it places "
                        "what the avatar's ARKit targets and geometry cannot and cross-checks the rest")


def _avatar_fp_options(args, word: str | None) -> dict | None:
    """{fp_map, landmarks} when --fp-map or --landmarks are given for the avatar ``word`` (None when neither is);
    a ConfigError when given for something else."""
    from ..bank.sources import BankSpec, is_avatar_path

    if args.fp_map is None and not args.landmarks:
        return None
    spec = BankSpec.parse(word) if word is not None and not is_avatar_path(word) else None
    rig = word if spec is None else spec.rig if spec.kind == "rig" else None
    flag_name = "--fp-map" if args.fp_map is not None else "--landmarks"
    if rig is None or not is_avatar_path(rig):
        raise ConfigError(f"{flag_name}: only for an avatar file (.glb, .gltf, .vrm), got {word}")
    return {"path": rig, "fp_map": args.fp_map, "landmarks": args.landmarks}


def _avatar_bank(args, word: str):
    """The bank of an avatar spec built from its rig with --fp-map/--landmarks, or None when neither is given."""
    options = _avatar_fp_options(args, word)
    if options is None:
        return None
    from ..bank.bank import build_bank
    from ..bank.fplandmarks import load_avatar
    from ..bank.sources import BankSpec

    spec = BankSpec.parse(word)
    return build_bank(load_avatar(**options), spec.recipes)


def run(args) -> int:
    """Run the action given."""
    return ACTIONS[args.bank_command](args)


def export(args) -> int:
    """``bank export``: the bank as a glTF asset."""
    from ..gltf.writer import write_gltf
    from ..pipeline.outputs import buffer_path
    from ..util.atomic import check_writable_folder

    _check_distinct(args.bank, {"output": args.output, "output buffer": buffer_path(args.output)})
    check_writable_folder(args.output)  # before loading (or building) the bank
    from ..solvers.base import region_layout

    bank = load_bank(args.bank)
    layout = region_layout(bank, args.regions)  # None (a rig bank's auto): the bank file's own quadrants
    bank = bank.with_layout(layout) if layout is not None else bank
    size = write_gltf(args.output, bank, layout=args.targets, extras={"bank_spec": args.bank})
    print_summary(args, f"wrote {args.output}: {bank.K} entries as {args.targets} morph targets, {bank.V} vertices, "
                        f"{size / 1e6:.1f} MB")
    return 0


def build(args) -> int:
    """``bank build``: a bank from a rig and recipes."""
    from ..bank.bank import build_bank
    from ..bank.recipes import BUILTIN, RIG
    from ..bank.sources import default_recipes, load_rig
    from ..util.atomic import check_writable_folder

    recipes = args.recipes or default_recipes(args.rig)
    _check_distinct(None, {"output": args.output}, recipes=None if recipes == RIG or recipes in BUILTIN else recipes,
                    fp_map=args.fp_map)
    check_writable_folder(args.output)  # before the build, not after it
    options = _avatar_fp_options(args, args.rig)
    if options is not None:
        from ..bank.fplandmarks import load_avatar

        rig = load_avatar(**options)
    else:
        rig = load_rig(args.rig)
    bank = build_bank(rig, recipes)
    bank.save(args.output)
    print_summary(args, f"wrote {args.output}: {bank.K} entries, {bank.V} vertices, {bank.P} feature points")
    return 0


def info(args) -> int:
    """``bank info``: what a bank holds, as text or JSON."""
    from ..bank.summary import bank_summary

    d = bank_summary(_avatar_bank(args, args.bank) or load_bank(args.bank))
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"bank      {d['name']} ({d['kind']})\nvertices  {d['vertices']}\nfaces     {d['faces']}\n"
              f"entries   {len(d['labels'])}: {', '.join(d['labels'])}\n"
              f"FPs       {len(d['fp'])}: {', '.join(d['fp'])}\n"
              f"FAPU      " + ", ".join(f"{k}={v:.4g}" for k, v in d["fapu"].items()) + f" {d['units']}\n"
              f"regions   {', '.join(d['regions'])}\nparts     {', '.join(d['parts'])}\n"
              f"FAP 2     {d['fap2']}\nFAP 1     {d['fap1']}")
    return 0


def preview(args) -> int:
    """``bank preview``: a contact sheet of the entries, or (--regions) the region layouts."""
    from ..bank.preview import contact_sheet
    from ..pipeline.options import parse_size
    from ..util.atomic import check_writable_folder

    if args.regions is not None:
        return regions_preview(args)
    if args.fps:
        return fps_preview(args)
    w, h = flag(parse_size, args.cell, "--cell")
    _check_distinct(args.bank, {"output": args.output}, fp_map=args.fp_map)
    check_writable_folder(args.output)  # before rendering every entry
    bank = _avatar_bank(args, args.bank) or load_bank(args.bank)
    contact_sheet(bank, args.output, cell=(w, h), columns=args.columns, yaw=args.yaw, gl=args.gl)
    print_summary(args, f"wrote {args.output}: {bank.K} entries")
    return 0


def fps_preview(args) -> int:
    """``bank preview --fps``: the feature points drawn on the neutral face (an avatar's as found)."""
    from ..bank.preview import fp_picture
    from ..bank.sources import BankSpec, is_avatar_path
    from ..util.atomic import check_writable_folder

    _check_distinct(args.bank, {"output": args.output}, fp_map=args.fp_map)
    check_writable_folder(args.output)
    spec = BankSpec.parse(args.bank)
    if spec.kind == "rig" and is_avatar_path(spec.rig):  # the rig's FPs as found: no bank to build
        from ..bank.fplandmarks import load_avatar

        face = load_avatar(spec.rig, fp_map=args.fp_map, landmarks=args.landmarks)
    else:
        _avatar_fp_options(args, args.bank)  # refuses --fp-map and --landmarks for other banks
        face = load_bank(args.bank)
    fp_picture(face, args.output, gl=args.gl)
    n = len(face.fp) if hasattr(face, "fp") else face.P
    print_summary(args, f"wrote {args.output}: {n} feature points")
    return 0


def regions_preview(args) -> int:
    """``bank preview --regions``: the region layouts drawn on the neutral face."""
    from ..bank.layouts import layout_names
    from ..bank.preview import regions_picture
    from ..util.atomic import check_writable_folder

    known = layout_names()
    names = known if args.regions == "all" else [n.strip() for n in args.regions.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ConfigError(f"--regions {args.regions}: expected all or a comma list of {', '.join(known)}")
    _check_distinct(args.bank, {"output": args.output})
    check_writable_folder(args.output)
    bank = load_bank(args.bank)
    regions_picture(bank, args.output, names)
    print_summary(args, f"wrote {args.output}: region layouts {', '.join(names)}")
    return 0


def _check_distinct(bank: str | None, outputs: dict, recipes: str | None = None, fp_map: str | None = None) -> None:
    """No output of an action is a file it reads (the bank spec ``bank``'s bank file or recipes, the ``recipes``
    file of a build, the FP map), or another output; before any work."""
    from ..bank.sources import BankSpec
    from ..util.paths import check_distinct

    # a spec names at most one file (the bank file, or a recipes file)
    check_distinct({"bank": (BankSpec.parse(bank).files() or [None])[0] if bank is not None else None,
                    "recipes": recipes, "FP map": fp_map}, outputs)


ACTIONS = {"build": build, "info": info, "preview": preview, "export": export}
