"""``python -m dse`` is the ``dse`` command (e.g. under ``torchrun -m dse train ...``)."""

from dse.apps.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
