"""The `geoid` command that `pip install` puts on the PATH: the engine-free command line
(consensus, eval, export, synth, scene, bench consensus); model commands are handed to a
`geoid-torch` binary on the PATH when one is installed."""

import sys


def main() -> None:
    from . import _native

    sys.exit(_native.cli(["geoid", *sys.argv[1:]]))


if __name__ == "__main__":
    main()
