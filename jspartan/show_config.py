"""``jspartan show-config CONFIG``: print a config with every key."""

from jspartan.config import load_config


def add_arguments(p):
    p.add_argument("config", help="configs/spartan.py[:variant] or spartan[:variant]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")


def run(args):
    print(load_config(args.config, args.set))
    return 0
