"""`prior policy-server`: serve a trained policy over Zenoh (prior/policy/act, prior/policy/info).

    prior policy-server [--checkpoint NAME|FILE|RUN]      torch, the same InferencePolicy as training
    prior policy-server --onnx policy.onnx                onnxruntime only (torch is never imported)

Both batch the calls of many clients (`--window-ms`), keep each client's recurrent state for
`--ttl` seconds of idleness in a table of `--max-clients` (PROTOCOL.md, "Policy API").
"""

from __future__ import annotations


def register(sub) -> None:
    from prior_common.protocol.session import add_zenoh_arguments

    p = sub.add_parser("policy-server", help="serve a policy to robots and sim2sim clients over Zenoh")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", default=None, help="a shipped policy name, a checkpoint or a run folder (torch)")
    src.add_argument("--onnx", default=None, metavar="FILE",
                     help="an exported graph (`prior export`), served with onnxruntime and without torch")
    p.add_argument("--mode", default="client", choices=("client", "router", "peer"),
                   help="client of a router (default), or a router itself (with --listen)")
    p.add_argument("--window-ms", type=float, default=1.0,
                   help="batching window: calls arriving within it after the oldest share one forward pass")
    p.add_argument("--ttl", type=float, default=60.0, help="seconds a client's state survives without a call")
    p.add_argument("--max-clients", type=int, default=256, help="client states kept at most")
    p.add_argument("--max-robots", type=int, default=1024, help="robots per call at most")
    p.add_argument("--threads", type=int, default=1, help="intra-op threads of torch / onnxruntime")
    add_zenoh_arguments(p, connect=True, listen=True)
    p.set_defaults(func=cmd_policy_server)


def server_kwargs(args) -> dict:
    return {"window_ms": args.window_ms, "ttl_s": args.ttl, "max_clients": args.max_clients,
            "max_robots": args.max_robots}


def cmd_policy_server(args) -> int:
    from prior_common.protocol.session import open_session

    if args.onnx:
        from services.learner.serving.onnx_server import OnnxPolicyService

        service = OnnxPolicyService(args.onnx, threads=args.threads, **server_kwargs(args))
        name, iteration = args.onnx, service.backend.iteration
    else:
        import torch

        from services.learner.serving.policy_server import PolicyService

        torch.set_num_threads(max(1, args.threads))
        service = PolicyService(args.checkpoint, **server_kwargs(args))
        name, iteration = service.loaded.name, service.loaded.iteration
    session = open_session(args.mode, connect=args.connect, listen=args.listen, config_file=args.zenoh_config)
    print(f"[policy] serving {name} (iteration {iteration}, {service.backend.name}) on prior/policy/act, "
          f"window {args.window_ms:g} ms, TTL {args.ttl:g} s, {args.max_clients} clients; READY", flush=True)
    try:
        service.serve(session)
    finally:
        session.close()
    return 0
