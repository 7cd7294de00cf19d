"""``make docs``: the API reference of the installed package as HTML pages, from its docstrings
and, for the C++ extension ``dse._core``, from its type stub ``_core.pyi`` (``make stubs``).
``python -m dse.apps.api_docs OUT`` writes ``OUT/index.html`` and one page per module. Needs
pdoc (the [dev] extra)."""

from __future__ import annotations

import pkgutil
import sys
import warnings
from pathlib import Path

__all__ = [
    "package_modules",
    "write_api_docs",
]


def package_modules() -> list[str]:
    """``dse`` and every module below it (its ``__all__`` lists names, not submodules, so pdoc
    would not find them by itself)."""
    import dse

    found = pkgutil.walk_packages(dse.__path__, prefix="dse.")
    return ["dse", *sorted(m.name for m in found if m.name != "dse.apps.api_docs")]


def write_api_docs(out: Path) -> list[Path]:
    """Writes the pages below ``out``; returns them. Raises RuntimeError when pdoc is missing."""
    try:
        import pdoc
        import pdoc.render
    except ModuleNotFoundError as err:  # the docs are a developer tool, pdoc a [dev] dependency
        raise RuntimeError(
            "make docs needs pdoc: pip install 'driving-style-encoder[dev]'"
        ) from err
    pdoc.render.configure(docformat="restructuredtext", show_source=False, search=True)
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # pdoc warns for every name it cannot resolve in a docstring; the pages are still right.
        warnings.simplefilter("ignore")
        pdoc.pdoc(*package_modules(), output_directory=out)
    return sorted(out.rglob("*.html"))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m dse.apps.api_docs OUT", file=sys.stderr)
        return 2
    try:
        pages = write_api_docs(Path(args[0]))
    except RuntimeError as err:
        print(f"dse docs: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {len(pages)} pages to {args[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
