"""``mvbench distill convert-mhr ASSET_DIR`` (the official MHR assets → the npz the body reads) and
``mvbench distill check-mhr ASSET`` (the JAX forward against the official outputs stored in it)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from mvbench.cli.distill import distill_app


@distill_app.command("convert-mhr")
def convert_mhr(
    asset_dir: Path = typer.Argument(
        ..., help="the official MHR assets (compact_v6_1.model, lod{N}.fbx, corrective_*.npz)"
    ),
    lod: int = typer.Option(1, "--lod", min=0, max=6, help="level of detail"),
    out: Optional[Path] = typer.Option(None, "--out", help="output npz (default mhr_lod{LOD}.npz)"),
    sam3dbody: Optional[Path] = typer.Option(
        None, "--sam3dbody", help="SAM 3D Body checkpoint: add its keypoint map and PCA buffers"
    ),
    check: int = typer.Option(8, "--check", min=0, help="random official forwards stored for check-mhr"),
) -> None:
    """Convert the official MHR assets to the npz `[model] body = "mhr:…"` reads (needs `mhr` + `pymomentum-cpu`)."""
    from mvbench.errors import InputError

    try:
        import mhr.mhr  # noqa: F401
    except ImportError as exc:
        raise InputError(
            asset_dir,
            f"the official reader is not importable here ({exc}); pymomentum-cpu has wheels "
            "for Python ≥ 3.12 only: run distill/convert_mhr.py standalone in such an "
            "environment (see its docstring)",
        ) from None
    from distill.convert_mhr import convert
    from mvbench._atomic import atomic_path
    from mvbench._outputs import check_output

    target = check_output(out or Path(f"mhr_lod{lod}.npz"), "--out", "file", inputs=[asset_dir, sam3dbody])
    with atomic_path(target, suffix=".npz") as staged:  # the standalone converter writes the staged file
        convert(asset_dir, lod, staged, sam3dbody, check)
    typer.echo(f"convert-mhr: wrote {target}")


@distill_app.command("check-mhr")
def check_mhr(asset: Path = typer.Argument(..., help="an asset written by convert-mhr --check N")) -> None:
    """Compare the JAX MHR forward with the official outputs stored at conversion (cm)."""
    from distill.mhr import check_against_official

    r = check_against_official(asset)
    ok = max(r["max_vertex_cm"], r["max_joint_cm"]) <= 1e-3
    typer.echo(
        f"check-mhr: {r['n']} parameter sets, max |Δ| vertices {r['max_vertex_cm']:.3g} cm, joints "
        f"{r['max_joint_cm']:.3g} cm — {'OK (≤ 1e-3 cm)' if ok else 'MISMATCH (> 1e-3 cm)'}"
    )
    if not ok:
        raise typer.Exit(1)
