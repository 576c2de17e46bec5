"""One Zenoh action from inside a lab namespace, for the attack tests (run as
`ip netns exec NS python fabric_probe.py CONFIG ACTION ARG [PAYLOAD_HEX]`): it prints one
JSON line saying what came back, so the test can assert the attack failed.

    get SELECTOR        {"replies": [{"ok": bool, "bytes": n, "text": first 200 chars}]}
    put KEY             {"put": true} (a put cannot tell whether anyone received it)
    subscribe KEY S     {"samples": n} received during S seconds
and {"open_error": "..."} when the session cannot even be opened (no certificate, ...).
"""
from __future__ import annotations

import json
import sys
import time


def main() -> int:
    import zenoh
    conf_path, action, arg = sys.argv[1], sys.argv[2], sys.argv[3]
    payload = bytes.fromhex(sys.argv[4]) if len(sys.argv) > 4 and action in ("get", "put") else b""
    try:
        session = zenoh.open(zenoh.Config.from_file(conf_path))
    except Exception as e:  # noqa: BLE001 - what the attacker sees
        print(json.dumps({"open_error": str(e)[:300]}))
        return 0
    try:
        if action == "get":
            out = []
            for r in session.get(arg, timeout=5.0, payload=payload or None):
                if r.ok is not None:
                    b = r.ok.payload.to_bytes()
                    out.append({"ok": True, "bytes": len(b), "text": b[:200].decode(errors="replace")})
                else:
                    b = r.err.payload.to_bytes()
                    out.append({"ok": False, "bytes": len(b), "text": b[:200].decode(errors="replace")})
            print(json.dumps({"replies": out}))
        elif action == "put":
            time.sleep(1.0)  # let the routes settle
            session.put(arg, payload)
            time.sleep(0.5)
            print(json.dumps({"put": True}))
        elif action == "subscribe":
            seen = []
            sub = session.declare_subscriber(arg, lambda s: seen.append(1))
            time.sleep(float(sys.argv[4]) if len(sys.argv) > 4 else 3.0)
            sub.undeclare()
            print(json.dumps({"samples": len(seen)}))
        else:
            raise SystemExit(f"unknown action {action}")
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
