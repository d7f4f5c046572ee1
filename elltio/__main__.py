"""``python -m elltio``: the same command line as the ``elltio`` script."""

from elltio.pipeline.cli import main

if __name__ == "__main__":
    main()
