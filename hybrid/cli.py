"""The ``hybrid`` command line (also ``python -m hybrid``).

Each subcommand parses its arguments and calls the library. Exit status and
what is printed:

* 0: done; results on stdout (``--json``: strict JSON, a non-finite number as
  ``null``);
* 2: bad input, one line on stderr naming the key or option and the fix,
  never a traceback: options are checked by the same rules as scene files
  (:mod:`hybrid.rules`), and output paths before anything is written
  (:mod:`hybrid.outputs`);
* 1: the simulation diverged: the summary on stdout, the typed error's one
  line on stderr, the results file kept with ``complete = false``;
* 3: an output could not be written: the device full, a quota exceeded, a
  read-only file system (:data:`hybrid.outputs.EXIT_WRITE`); one line
  naming the file; nothing is left under the output's name (a previous
  file of that name stays as it was);
* 130 / 143: stopped by SIGINT (Ctrl-C) / SIGTERM: one line on stderr; a
  running simulation first writes its frames so far (``complete = false``).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

from . import data
from .interrupt import Interrupted, StopSignals, exit_status
from .outputs import EXIT_WRITE, AtomicDir, final_name, write_failure
from .progress import setup_cli_logging
from .rules import Number, Rule, rules_of

#: the --camera choices (checked against the scene's joints: hybrid.render.stage.check_camera)
CAMERA_HELP = ("side (the whole model, the default), close (the first moving joint close "
               "up) or the name of a moving joint to frame close up")
ANTIALIAS_HELP = ("4x multisampling in the video (stills always have it): smoother edges, "
                  "about three times the time a frame takes drawn in software")
SURFACE_HELP = ("what the skin and muscles are drawn as: smooth (the label volume's smooth "
                "surfaces carried by the cells, the default) or cells (the simulation mesh)")


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block) and exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _option(rule: Rule):
    """An argparse ``type`` that checks the text with a rule (the message names the option)."""
    numeric = isinstance(getattr(rule, "rule", rule), Number)

    def parse(text: str):
        value = text
        if numeric:
            try:
                value = int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    raise argparse.ArgumentTypeError(
                        f"must be {rule.describe()}, got {text!r}") from None
        try:
            return rule(value)
        except (ValueError, TypeError):
            raise argparse.ArgumentTypeError(f"must be {rule.describe()}, got {text!r}") from None
    return parse


def _scene_input(name) -> str | None:
    """The scene file a ``simulate`` argument names (None for a shipped name)."""
    return name if str(name).lower().endswith(".toml") else None


def _cmd_build(args) -> int:
    from .anatomy import BuildSettings, build_tissues, load_table, load_volume, source_paths
    from .anatomy.export import export_meshes, export_names, slice_overlay

    if args.labels is None:
        vol_path, tab_path = source_paths(args.anatomy)
        tab_path = args.tissues or tab_path
    else:
        vol_path = args.labels
        if args.tissues is None:
            raise CliError("a label volume needs its tissue table: pass --tissues TABLE.json")
        tab_path = args.tissues
    table = load_table(tab_path)
    volume = load_volume(vol_path, spacing=table.spacing, origin=table.origin)
    settings = BuildSettings(slice_step=args.slice_step, fat_rays=args.rays,
                             muscle_order=args.muscle_order, merge_distance=args.merge_distance)
    if args.out:
        from .outputs import check_paths
        check_paths({"label volume": vol_path, "tissue table": tab_path}, {})
        if pathlib.Path(args.out).exists() and not pathlib.Path(args.out).is_dir():
            raise CliError(f"--out {args.out} is a file; give a directory for the meshes")
    tm = build_tissues(volume, table, settings, progress=not args.quiet)
    if args.json:
        from .scene import strict_json
        print(strict_json(tm.counts(), non_finite="null"))
    else:
        print(tm.counts_table())
    if args.out:
        from .outputs import check_paths
        out = pathlib.Path(args.out)
        names = [p.name for p in export_names(tm, args.format)] + ["slices.png"]
        check_paths({"label volume": vol_path, "tissue table": tab_path},
                    {f"--out {n}": out / n for n in names})
        with AtomicDir(out) as d:  # the meshes and the overlay moved in together
            paths = export_meshes(tm, d.tmp, args.format)
            slice_overlay(volume, tm, d.tmp / "slices.png")
        if not args.json:
            print(f"wrote {len(paths)} meshes and {out / 'slices.png'} to {args.out}")
    return 0


def _cmd_scenes(args) -> int:
    from .scene import list_scenes
    for name, desc in list_scenes().items():
        print(f"{name:18s} {desc}")
    return 0


def _cmd_simulate(args) -> int:
    from .outputs import check_paths
    from .run import format_summary, run_scene
    from .scene import load_scene, strict_json
    if args.video and not args.video.lower().endswith(".mp4"):
        raise CliError(f"--video must name an .mp4 file, got {args.video!r}")
    # (run_scene checks the video settings before it builds or writes anything)
    check_paths({"scene file": _scene_input(args.scene)}, {"--out": args.out,
                                                          "--video": args.video})
    scene = load_scene(args.scene)
    check_paths(scene.input_files(), {"--out": args.out, "--video": args.video})
    if args.motion:
        check_paths({"--motion": args.motion}, {"--out": args.out, "--video": args.video})
        scene = scene.with_motion(args.motion, args.motion_convention)
    elif args.motion_convention:
        raise CliError("--motion-convention needs --motion FILE")
    scene = scene.with_overrides(
        solver=args.solver, integrator=args.integrator, dt=args.dt, duration=args.duration,
        substeps=args.substeps, stiff_substeps=args.stiff_substeps, backend=args.backend)
    if args.excitations:
        check_paths({"--excitations": args.excitations}, {"--out": args.out,
                                                          "--video": args.video})
        scene = scene.with_excitations(args.excitations)
    summary = run_scene(scene, out=args.out, video=args.video, camera=args.camera,
                        colormap=args.colormap, surface=args.surface,
                        width=args.width, height=args.height, fps=args.fps,
                        progress=not args.quiet, antialias=args.antialias)
    if summary["stopped_by"]:
        kept = [p for p in (args.out, args.video) if p]
        print(f"hybrid simulate: {summary['error']}; {summary['frames']} frames written"
              + (f" to {' and '.join(kept)} (complete = false)" if kept else ""),
              file=sys.stderr)
        return exit_status(summary["stopped_by"])
    if args.json:
        print(strict_json(summary, non_finite="null"))
    else:
        print(format_summary(summary))
        for kind, path in (("results", args.out), ("video", args.video)):
            if path:
                print(f"wrote {kind}: {path}")
    if summary["error"]:
        print(f"hybrid simulate: {summary['error']}", file=sys.stderr)
        return 1
    return 0


def _cmd_batch(args) -> int:
    from .batch import run_many
    from .scene import strict_json
    summaries = run_many(args.scenes, out_dir=args.out_dir, workers=args.workers,
                         progress=not args.quiet)
    if args.json:
        print(strict_json(summaries, non_finite="null"))
    for s in summaries if not args.json else ():
        angles = ", ".join(f"{j} {v:.1f}" for j, v in s["peak_deg"].items())
        print(f"{s['scene']}: {s['simulated_s']:.3f} s simulated, real-time factor "
              f"{s['real_time_factor']:.2f}, peak {angles} deg"
              + (f", results {s['results']}" if s["results"] else "")
              + (f"; {s['error']}" if s["error"] else ""))
    return 1 if any(s["error"] for s in summaries) else 0


def _cmd_export(args) -> int:
    from .export import export_opensim
    paths = export_opensim(args.results, args.opensim, model=args.opensim_model)
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_files(args) -> int:
    if args.name:
        print(data.path(args.name))
        return 0
    for name in data.shipped():
        print(f"{data.path(name)}  {data.FILES.get(name, 'a shipped scene')}")
    return 0


def _cmd_render(args) -> int:
    out = args.out
    if args.mesh_sequence:
        from .render import export_mesh_sequence
        paths = export_mesh_sequence(args.results, out, args.colormap, args.mesh_format,
                                     args.frames, progress=not args.quiet,
                                     surface=args.surface)
        print(f"wrote {len(paths)} meshes to {out}")
        return 0
    from .render.draw import ANIMATION_SUFFIXES
    if pathlib.Path(out).suffix.lower() in ANIMATION_SUFFIXES:
        from .render import export_animation
        path = export_animation(args.results, out, args.frames, fps=args.fps,
                                surface=args.surface)
        print(f"wrote {path}")
        return 0
    from .render import render_results
    path = render_results(args.results, out, camera=args.camera, colormap=args.colormap,
                          surface=args.surface, frames=args.frames, width=args.width,
                          height=args.height, fps=args.fps or 30, progress=not args.quiet,
                          antialias=True if args.antialias else None)
    print(f"wrote {path}")
    return 0


def _cmd_report(args) -> int:
    from .report.cluster import executor
    if pathlib.Path(args.out).exists() and not pathlib.Path(args.out).is_dir():
        raise CliError(f"--out {args.out} is a file; a report goes into a directory")
    scenes = args.scenes or data.REPORT_SCENES
    # the report's files are written into a temporary directory beside --out
    # and moved in whole when all are written (hybrid.outputs.AtomicDir)
    with AtomicDir(args.out) as d:
        out = str(d.tmp)
        if args.which == "gait":
            from .report.gait import run_gait
            if not args.motion:
                raise CliError("report gait needs --motion FILE (recorded kinematics)")
            run_gait(args.motion, out, excitations=args.excitations,
                     convention=args.motion_convention,
                     scene=args.scenes[0] if args.scenes else data.MAIN_SCENE,
                     progress=not args.quiet)
            print(open(f"{out}/gait.md").read())
        else:
            with executor(args.scheduler) as ex:
                if args.which == "moment-arms":
                    from .anatomy import source
                    from .report.moment_arms import run_moment_arms
                    from .scene import load_scene
                    scene = args.scenes[0] if args.scenes else data.MAIN_SCENE
                    run_moment_arms(scene, out, joints=args.joints or list(
                        source(load_scene(scene).anatomy.source).joints))
                    print(open(f"{out}/moment_arms.md").read())
                elif args.which == "isometric":
                    from .report.isometric import run_isometric
                    run_isometric(args.scenes[0] if args.scenes else data.MAIN_SCENE, out,
                                  executor=ex, progress=not args.quiet)
                    print(open(f"{out}/isometric.md").read())
                elif args.which == "crease":
                    from .report.crease import run_crease
                    run_crease(args.scenes[0] if args.scenes else data.MAIN_SCENE, out,
                               executor=ex, progress=not args.quiet)
                    print(open(f"{out}/crease.md").read())
                elif args.which == "stiffness":
                    from .report.stiffness import run_stiffness
                    run_stiffness(args.scenes[0] if args.scenes else "co_contraction", out,
                                  executor=ex, progress=not args.quiet)
                    print(open(f"{out}/stiffness.md").read())
                elif args.which == "step-size":
                    from .report.step_size import SCENES, run_step_size
                    run_step_size(args.scenes or SCENES, out, executor=ex,
                                  duration=0.05 if args.quick else None,
                                  progress=not args.quiet)
                    print(open(f"{out}/step_size.md").read())
                elif args.which == "error-vs-runtime":
                    from .report.error_runtime import run_sweep
                    from .scene import strict_json
                    summary = run_sweep(scenes, out, executor=ex, quick=args.quick,
                                        progress=not args.quiet)
                    print(strict_json(summary, non_finite="null", indent=1))
                else:
                    from .report.stability import run_map
                    run_map(scenes, out, steps=args.steps, executor=ex, progress=not args.quiet)
                    print(open(f"{out}/stability.md").read())
    print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .anatomy.build import BuildSettings
    from .render.video import SURFACES, VideoSettings
    from .scene import SimulationSettings
    sim = {k: _option(r) for k, r in rules_of(SimulationSettings).items()}
    video = {k: _option(r) for k, r in rules_of(VideoSettings).items()}
    build = {k: _option(r) for k, r in rules_of(BuildSettings).items()}
    p = _Parser(prog="hybrid", description="Muscle-driven motion with elastic "
                                "muscle and fat. SI units; angles on the command line in degrees.")
    from . import __version__
    p.add_argument("--version", action="version", version=f"hybrid {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sc = sub.add_parser("scenes", help="list the shipped scenes")
    sc.set_defaults(func=_cmd_scenes)
    fl = sub.add_parser("files", help="where the package's own files are installed",
                        description="List the files the package ships (phantoms, tissue "
                        "tables, the MJCF skeleton, the scenes, NOTICE) with their installed "
                        "paths, or print the path of one: hybrid files leg.xml.")
    fl.add_argument("name", nargs="?", help="one file, e.g. leg.xml or scenes/knee_flexion.toml")
    fl.set_defaults(func=_cmd_files)
    simulate = sub.add_parser("simulate", help="run a scene",
                              description="Run a scene (a shipped name or a .toml file); show "
                              "progress; print a summary. Exit 1 if the simulation diverged.")
    simulate.add_argument("scene", help="scene name (see 'hybrid scenes') or path to a .toml file")
    simulate.add_argument("--solver", choices=("hybrid", "pure"))
    simulate.add_argument("--integrator", choices=("paper", "symplectic", "implicit"))
    simulate.add_argument("--dt", type=sim["dt"], help="time step, s")
    simulate.add_argument("--substeps", type=sim["substeps"], help="elastic substeps per step")
    simulate.add_argument("--stiff-substeps", type=sim["stiff_substeps"],
                    help="substeps of the stiff cells only (multirate symplectic)")
    simulate.add_argument("--backend", choices=("auto", "numpy", "numba"),
                    help="force evaluation: numba kernels or the numpy reference")
    simulate.add_argument("--duration", type=sim["duration"],
                          help="simulated time, s (with --motion: the file's time range)")
    simulate.add_argument("--motion", help="recorded kinematics (.mot, .sto or .csv) driving the "
                          "joints whose OpenSim coordinates it names (hip_flexion_r, "
                          "knee_angle_r, ...), kinematically")
    simulate.add_argument("--motion-convention", choices=("rajagopal", "gait2392"),
                          help="the motion's signs: rajagopal (knee flexion positive, the "
                          "default) or gait2392 (negative)")
    simulate.add_argument("--excitations", help="per-muscle excitations (.sto, .mot or .csv; columns "
                    "by muscle or OpenSim name) instead of the scene's schedule")
    simulate.add_argument("--out", help="results file (.h5)")
    simulate.add_argument("--video", help="video file (.mp4), rendered while simulating")
    simulate.add_argument("--camera", default="side", help=CAMERA_HELP)
    simulate.add_argument("--colormap", default="none", choices=("none", "area", "deformation"),
                    help="colour map on the skin of the video")
    simulate.add_argument("--surface", default="smooth", choices=SURFACES, help=SURFACE_HELP)
    simulate.add_argument("--width", type=video["width"], default=640, help="pixels (16-4096)")
    simulate.add_argument("--height", type=video["height"], default=480, help="pixels (16-4096)")
    simulate.add_argument("--fps", type=video["fps"], default=30, help="frames per second of video")
    simulate.add_argument("--antialias", action="store_true", help=ANTIALIAS_HELP)
    simulate.add_argument("--quiet", action="store_true", help="no progress bar")
    simulate.add_argument("--json", action="store_true", help="print the summary as JSON")
    simulate.set_defaults(func=_cmd_simulate)
    bt = sub.add_parser("batch", help="run many scenes at once, one process each",
                        description="Run independent scenes at once over this machine's cores "
                        "(hybrid.batch.run_many): one line per run, in the order given. Exit 1 "
                        "if any diverged.")
    bt.add_argument("scenes", nargs="+", help="scene names or .toml files")
    bt.add_argument("--out-dir", help="results files NNN_<scene>.h5 here (default: none)")
    bt.add_argument("--workers", type=_option(Number(1, 1024, integer=True)),
                    help="processes (default: the cores)")
    bt.add_argument("--quiet", action="store_true", help="no progress bar")
    bt.add_argument("--json", action="store_true", help="print the summaries as JSON")
    bt.set_defaults(func=_cmd_batch)
    rd = sub.add_parser("render", help="draw a results file",
                        description="Draw a results file again: a video (.mp4, every frame or "
                        "--frames), a sheet of stills (.png, --frames, default 100 200 300), an "
                        "animated glTF scene for Blender (.glb: skin and muscles as morph "
                        "targets, bones as moving nodes), a USD stage for long runs and the "
                        "film tools (.usdc, .usda, .usdz: time-sampled points; needs the 'usd' "
                        "extra), or with --mesh-sequence one mesh file per frame into the "
                        "directory --out.")
    rd.add_argument("results", help="results file (.h5) from 'hybrid simulate --out'")
    rd.add_argument("--out", required=True,
                    help="FILE.mp4, FILE.png, FILE.glb, FILE.usdc|usda|usdz, or a directory")
    rd.add_argument("--colormap", default="none", choices=("none", "area", "deformation"))
    rd.add_argument("--surface", default="smooth", choices=SURFACES, help=SURFACE_HELP)
    rd.add_argument("--frames", type=int, nargs="+", help="frame numbers (0-based)")
    rd.add_argument("--camera", default="side", help=CAMERA_HELP)
    rd.add_argument("--width", type=video["width"], default=640, help="pixels (16-4096)")
    rd.add_argument("--height", type=video["height"], default=480, help="pixels (16-4096)")
    rd.add_argument("--fps", type=_option(Number(1, 1000, integer=True, unit="frames/s")),
                    help="frames per second: of the video (1-240, default 30), or the rate a "
                    ".glb/USD animation is resampled to (1-1000, default: the run's own)")
    rd.add_argument("--antialias", action="store_true", help=ANTIALIAS_HELP)
    rd.add_argument("--mesh-sequence", action="store_true",
                    help="export meshes (skin colours = colour map) instead of images")
    rd.add_argument("--mesh-format", default="ply", choices=("ply", "glb"))
    rd.add_argument("--quiet", action="store_true", help="no progress bar")
    rd.set_defaults(func=_cmd_render)
    ex = sub.add_parser("export", help="a results file in OpenSim's formats",
                        description="Write a results file's joint angles (.mot, degrees) and "
                        "each muscle's excitation, activation, force, fibre length and moment "
                        "arm (.sto, OpenSim's names where they exist) into a directory.")
    ex.add_argument("results", help="results file (.h5) from 'hybrid simulate --out'")
    ex.add_argument("--opensim", required=True, metavar="DIR", help="output directory")
    ex.add_argument("--opensim-model", metavar="MODEL.osim",
                    help="check names and ranges against this OpenSim model: muscles it lacks "
                    "are left out of the states and controls, coordinates leaving its ranges "
                    "reported (default: Rajagopal 2016's ranges)")
    ex.set_defaults(func=_cmd_export)
    rp = sub.add_parser("report", help="error against run time; stability map; isometric torque; "
                        "moment arms against MyoLeg; co-contraction stiffness; deep flexion",
                        description="error-vs-runtime: sweep solvers, integrators and time steps "
                        "against a converged reference (CSV, log-log plot, markdown table). "
                        "stability: stiffness x dt x integrator map (CSV, picture, table). "
                        "isometric: the knee held at 0-120 deg in 15 deg steps with the "
                        "contracting muscles fully active (isometric.csv, plot, table; --scenes "
                        "takes one scene). moment-arms: each joint (--joints) swept passively, every "
                        "crossing muscle's excursion moment arm beside MyoLeg's (needs the "
                        "'myoleg' extra; moment_arms.csv, plot, table; --scenes takes one "
                        "scene). stiffness: the co_contraction scene's knee stiffness to its "
                        "torque pulse at several co-contraction levels (stiffness.csv, table; "
                        "--scenes takes one scene). crease: the knee held at 120 and 125 deg "
                        "with the tissue contact off, on the skin, and on the skin and the "
                        "bones, its skin probed for vertices "
                        "inside the skin, a muscle or a bone (crease.csv, table; --scenes "
                        "takes one scene). gait: a recorded motion (--motion, --excitations, "
                        "--motion-convention) run through the scene, each muscle's "
                        "musculotendon length beside MyoLeg's and the tissue's health per frame "
                        "(gait.csv, health.csv, gait.md, gait.png). step-size: each scene "
                        "(--scenes; default the shipped scenes whose joints move) over its "
                        "whole run at its shipped dt, dt/2 and dt/4 against dt/8: every "
                        "joint's angle and the cells' volumes (step_size.csv, table; --quick: "
                        "0.05 s each). Runs go through a process pool or --scheduler.")
    rp.add_argument("which", choices=("error-vs-runtime", "stability", "isometric",
                                      "moment-arms", "stiffness", "crease", "gait",
                                      "step-size"))
    rp.add_argument("--motion", help="gait: the recorded kinematics (.mot, .sto, .csv)")
    rp.add_argument("--excitations", help="gait: its controls (.sto, .mot, .csv)")
    rp.add_argument("--motion-convention", choices=("rajagopal", "gait2392"),
                    default="rajagopal", help="gait: the motion's signs")
    rp.add_argument("--scenes", nargs="+", help="scenes (default: single_muscle knee_flexion)")
    rp.add_argument("--out", default="out/report", help="output directory")
    rp.add_argument("--quick", action="store_true", help="a small sweep (seconds, for tests)")
    rp.add_argument("--joints", nargs="+",
                    help="moment-arms: the joints to sweep, one at a time (default: every joint "
                         "of the scene's anatomy)")
    rp.add_argument("--steps", type=_option(Number(1, 100_000, integer=True)), default=100,
                    help="steps per stability-map cell (1-100000)")
    rp.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on a Dask cluster (e.g. tcp://host:8786; needs the 'cluster' "
                    "extra) instead of a local process pool")
    rp.add_argument("--quiet", action="store_true", help="no progress bar; only warnings")
    rp.set_defaults(func=_cmd_report)
    b = sub.add_parser("build", help="build the tissue model from a label volume",
                       description="Build tissue cells from a label volume (a shipped phantom "
                       "when LABELS is left out); print the counts beside the paper's Table 1.")
    b.add_argument("labels", nargs="?", help="label volume (.h5, .nii, .nii.gz or .npy)")
    b.add_argument("--anatomy", choices=("myoleg", "phantom"), default="myoleg",
                   help="the shipped phantom built when LABELS is left out: the MyoLeg-based "
                   "one (default) or the drawn one")
    b.add_argument("--tissues", help="tissue table (JSON)")
    b.add_argument("--slice-step", type=build["slice_step"], default=5,
                   help="use every K-th slice (default 5)")
    b.add_argument("--rays", type=build["fat_rays"], default=None,
                   help="rays of the fat ring, 3-64 (default 12)")
    b.add_argument("--muscle-order", type=build["muscle_order"], default=None,
                   help="polygon order of every muscle, 3-8 (default: the table's)")
    b.add_argument("--merge-distance", type=build["merge_distance"], default=0.006,
                   help="shared-vertex merge distance, m (default 0.006)")
    b.add_argument("--out", help="directory for the meshes and the slice overlay image")
    b.add_argument("--format", choices=("ply", "obj", "glb"), default="ply")
    b.add_argument("--json", action="store_true", help="print the counts as JSON")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_build)
    return p


def _write_message(e: OSError) -> str:
    """One line for an output the device would not take: which file, why, what to do."""
    import re
    name = e.filename or (re.search(r"filename = '([^']+)'", str(e)) or [None, None])[1]
    where = f" {final_name(name)}" if name else ""
    return (f"could not write{where}: {os.strerror(e.errno)}; nothing was left under the "
            f"output's name: free space on the device or choose another output")


def main(argv=None) -> int:
    """Run one command; returns its exit status (see the module docstring)."""
    from .elastic import DivergenceError
    parser = build_parser()
    command = ""
    with StopSignals():
        try:
            try:
                args = parser.parse_args(argv)
            except SystemExit as e:  # --help, or a usage error already printed
                return e.code if isinstance(e.code, int) else 2
            command = args.command
            setup_cli_logging(quiet=getattr(args, "quiet", False))
            return args.func(args)
        except BrokenPipeError:  # the reader went away (| head): nothing left to say
            sys.stderr.close()
            return 0
        except OSError as e:
            if not write_failure(e):
                print(f"hybrid {command}: error: {e}", file=sys.stderr)
                return 2
            print(f"hybrid {command}: error: {_write_message(e)}", file=sys.stderr)
            return EXIT_WRITE
        except (CliError, ValueError, KeyError) as e:
            msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
            print(f"hybrid {command}: error: {msg}", file=sys.stderr)
            return 2
        except DivergenceError as e:
            print(f"hybrid {command}: {e}", file=sys.stderr)
            return 1
        except (Interrupted, KeyboardInterrupt) as e:
            sig = e if isinstance(e, Interrupted) else Interrupted(2)
            print(f"hybrid {command}: interrupted by {sig.name}", file=sys.stderr)
            return sig.exit_status


if __name__ == "__main__":
    raise SystemExit(main())
