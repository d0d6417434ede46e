"""``stereonav certs``: the bus's TLS certificates, a CA and the certificates it signs
(``shared.bus.certs``), for ``tls/`` endpoints and mutual TLS between routers."""

from __future__ import annotations

import argparse
from pathlib import Path

from shared.bus.certs import DEFAULT_CLIENTS, DEFAULT_HOSTS, make_certificates


def cmd_certs(args: argparse.Namespace) -> int:
    try:
        issued = make_certificates(args.out, tuple(args.hosts), tuple(args.clients),
                                   days=args.days, owner_uid=args.owner_uid)
    except PermissionError as e:  # chown to another user needs root
        raise ValueError(f"certs: {e.filename}: cannot give it to uid {args.owner_uid} "
                         "(run as root, e.g. with sudo)") from None
    for item in issued:
        print(f"{item.name}: {item.cert_path} (key {item.key_path})")
    print(f"every process trusts {args.out / 'ca.pem'} (STEREONAV_ZENOH_TLS_ROOT_CA); "
          "keep ca.key off the hosts")
    return 0


def add_certs_parser(sub: argparse._SubParsersAction) -> None:
    """The `certs` subcommand of `stereonav`."""
    c = sub.add_parser("certs", help="a CA, a router certificate and client certificates for "
                       "TLS on the bus (docs/operations.md)")
    c.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="where to write them (never overwritten; keep it out of git)")
    c.add_argument("--hosts", nargs="+", default=list(DEFAULT_HOSTS), metavar="HOST",
                   help="names and addresses the routers are reached at "
                   f"(default {' '.join(DEFAULT_HOSTS)})")
    c.add_argument("--clients", nargs="+", default=list(DEFAULT_CLIENTS), metavar="NAME",
                   help=f"one client certificate per name (default {' '.join(DEFAULT_CLIENTS)})")
    c.add_argument("--days", type=int, default=365, help="validity of the router and client "
                   "certificates (default 365; the CA's is ten years)")
    c.add_argument("--owner-uid", type=int, default=None, metavar="UID",
                   help="chown the router and client keys to UID (10001: the image's user)")
    c.set_defaults(func=cmd_certs)
