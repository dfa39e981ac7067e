import sys

try:
    from .cli import main
except KeyboardInterrupt:  # a Ctrl-C before the command line's own handlers are installed
    print("warp-pcisph: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
