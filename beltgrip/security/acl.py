"""Zenoh access control for a robot/workstation deployment, built from the topic table.

    python -m beltgrip.security.acl [--namespace hand0] [--toml]

prints the router's `access_control` config (JSON, or the TOML table that
pipelines/secure_robot.toml embeds; a test checks the file still equals this output).

Policy (issue 10: "only the workstation's identity may publish commands and goals;
everyone else may at most read"):
- default: deny. A session whose certificate CN is not listed gets nothing: it can open a
  TLS link (its certificate is signed by the CA) but cannot publish or subscribe.
- the workstation (CN beltgrip-workstation) may publish the workstation's topics
  (perception, control.command, control.goal, control.state, sim.truth) and node status;
- the robot (CN beltgrip-robot) may publish the robot's topics (camera, hand.state) and
  node status, and NOT commands or goals: a compromised camera process cannot move the
  motors;
- readers (`reader_cns`, e.g. a monitoring laptop) may subscribe and receive, nothing else;
- every listed identity may subscribe to and receive everything in the namespace (the
  motor bridge must receive commands, perception images).

Zenoh applies a rule per link ("face"): `ingress` filters what a session sends to the
router, `egress` what the router forwards to it. So "publish X" is `put` ingress on X,
and "receive" is `put` egress. Declarations (subscribers, queryables, liveliness tokens)
are allowed both ways for listed identities: a publisher only sends once it has learnt
of a matching subscriber, so denying declarations would silently break delivery.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from beltgrip import toml_text
from beltgrip.schemas import topics
from beltgrip.security.certs import ROBOT_CN, WORKSTATION_CN

# Which host's identity publishes each topic of the table. Every topic must be listed
# (a test checks), so a new topic cannot silently become unpublishable or open to all.
PUBLISHER: dict[str, str] = {
    "camera.color": "robot",
    "camera.depth": "robot",
    "camera.info": "robot",
    "hand.state": "robot",
    "perception.object": "workstation",
    "perception.overlay": "workstation",
    "control.command": "workstation",
    "control.state": "workstation",
    "control.goal": "workstation",
    "motors.request": "workstation",  # the operator's reboot request: like a command
    "sim.truth": "workstation",
    "node.status": "both",
}
DECLARATIONS = [
    "declare_subscriber",
    "declare_queryable",
    "query",
    "reply",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]


def publish_keys(role: str, namespace: str = topics.DEFAULT_NAMESPACE) -> list[str]:
    """Key expressions `role` ("robot" or "workstation") may publish on."""
    missing = set(topics.TOPICS) - set(PUBLISHER)
    if missing:
        raise KeyError(f"topics without a publisher role in beltgrip.security.acl: {missing}")
    return [
        topics.wildcard(name, namespace) for name, who in PUBLISHER.items() if who in (role, "both")
    ]


def access_control(
    namespace: str = topics.DEFAULT_NAMESPACE,
    robot_cns: tuple[str, ...] = (ROBOT_CN,),
    workstation_cns: tuple[str, ...] = (WORKSTATION_CN,),
    reader_cns: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The router's `access_control` config value (see the module docstring)."""
    everything = [topics.namespace_wildcard(namespace)]
    rules: list[dict[str, Any]] = [
        {
            "id": "declare",
            "messages": DECLARATIONS,
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": everything,
        },
        {
            "id": "receive",
            "messages": ["put"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": everything,
        },
        {
            "id": "publish_robot",
            "messages": ["put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": publish_keys("robot", namespace),
        },
        {
            "id": "publish_workstation",
            "messages": ["put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": publish_keys("workstation", namespace),
        },
    ]
    subjects = [
        {"id": "robot", "cert_common_names": list(robot_cns)},
        {"id": "workstation", "cert_common_names": list(workstation_cns)},
    ]
    policies = [
        {"id": "robot", "rules": ["declare", "receive", "publish_robot"], "subjects": ["robot"]},
        {
            "id": "workstation",
            "rules": ["declare", "receive", "publish_workstation"],
            "subjects": ["workstation"],
        },
    ]
    if reader_cns:
        subjects.append({"id": "readers", "cert_common_names": list(reader_cns)})
        policies.append({"id": "readers", "rules": ["declare", "receive"], "subjects": ["readers"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def to_toml(acl: dict[str, Any], table: str) -> str:
    """`acl` as the TOML table `table` (one line per rule, subject and policy)."""
    lines = [f"[{table}]"]
    for k, v in acl.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            lines.append(f"{k} = [")
            lines += [f"  {toml_text.value(x)}," for x in v]
            lines.append("]")
        else:
            lines.append(f"{k} = {toml_text.value(v)}")
    return "\n".join(lines) + "\n"


ROUTER_TABLE = 'nodes.router.params.zenoh."access_control"'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m beltgrip.security.acl",
        description="Print the router's Zenoh access control for the robot/workstation split.",
    )
    ap.add_argument("--namespace", default=topics.DEFAULT_NAMESPACE)
    ap.add_argument("--reader", action="append", default=[], help="a read-only CN (repeatable)")
    ap.add_argument("--toml", action="store_true", help=f"as the TOML table [{ROUTER_TABLE}]")
    args = ap.parse_args(argv)
    acl = access_control(args.namespace, reader_cns=tuple(args.reader))
    print(to_toml(acl, ROUTER_TABLE) if args.toml else json.dumps(acl, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
