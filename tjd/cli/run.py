"""``tjd run``: the streaming daemon."""

from __future__ import annotations

import argparse
import logging
import sys

from ..errors import ConfigError, TjdError
from ._shared import add_set_option

__all__ = ["HELP", "add_arguments", "main"]

HELP = "run the daemon: Zenoh intake, planning, fixed-rate setpoints"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", metavar="FILE", help="YAML config merged over the shipped default.yaml"
    )
    add_set_option(
        parser, "override one config key (YAML value), e.g. --set stream.rate_hz=1000; repeatable"
    )
    parser.add_argument(
        "--log-level",
        choices=("debug", "info", "warning", "error", "critical"),
        help="overrides log.level",
    )
    parser.add_argument(
        "--print-config", action="store_true", help="print the effective config as JSON and exit"
    )


def main(args: argparse.Namespace) -> int:
    from ..config.loader import load_config

    overrides = list(args.overrides or [])
    if getattr(args, "log_level", None):
        overrides.append(f"log.level={args.log_level}")
    try:
        config = load_config(args.config, overrides)
    except ConfigError as exc:
        print(f"tjd run: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "print_config", False):
        import json

        print(json.dumps(config.to_dict(), indent=2))
        return 0
    try:
        from ..daemon.logsetup import configure_logging

        configure_logging(config.log.level)
    except ImportError:  # pragma: no cover - ops module missing
        logging.basicConfig(
            level=config.log.level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
        )
    # Switch threads often: Zenoh callbacks and the intake must not keep the
    # setpoint loop waiting for the GIL for the default 5 ms.
    sys.setswitchinterval(0.0005)
    from ..daemon.service import Daemon

    try:
        daemon = Daemon(config, config_path=args.config, overrides=overrides)
        return daemon.run()
    except ConfigError as exc:
        print(f"tjd run: {exc}", file=sys.stderr)
        return 2
    except TjdError as exc:
        logging.getLogger("tjd.daemon").critical("cannot run: %s", exc)
        return 1
    except Exception as exc:
        logging.getLogger("tjd.daemon").critical("cannot run: %s", exc, exc_info=True)
        return 1


def _standalone() -> int:
    parser = argparse.ArgumentParser(prog="tjd run", description=HELP)
    add_arguments(parser)
    return main(parser.parse_args())


if __name__ == "__main__":  # `python -m tjd.cli.run` works too
    sys.exit(_standalone())
