"""`prior policy-server`: serve a trained policy over Zenoh (prior/policy/act, prior/policy/info)."""

from __future__ import annotations


def register(sub) -> None:
    from prior_common.protocol.session import add_zenoh_arguments

    p = sub.add_parser("policy-server", help="serve a policy to robots and sim2sim clients over Zenoh")
    p.add_argument("--checkpoint", default=None, help="a shipped policy name, a checkpoint or a run folder")
    p.add_argument("--mode", default="client", choices=("client", "router", "peer"))
    add_zenoh_arguments(p, connect=True, listen=True)
    p.set_defaults(func=cmd_policy_server)


def cmd_policy_server(args) -> int:
    from prior_common.protocol.session import open_session
    from services.learner.serving.policy_server import PolicyService, serve

    service = PolicyService(args.checkpoint)
    session = open_session(args.mode, connect=args.connect, listen=args.listen, config_file=args.zenoh_config)
    print(f"[policy] serving {service.loaded.name} (iteration {service.loaded.iteration}) on prior/policy/act",
          flush=True)
    try:
        serve(session, service)
    finally:
        session.close()
    return 0
