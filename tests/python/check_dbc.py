#!/usr/bin/env python3
"""Checks firmware/shovel-daq.dbc against the firmware's own encoder.

Reads the JSON lines printed by `cargo run -p shovel-firmware --example dbc_vectors` on stdin. For
every vector it decodes the frame with cantools and the DBC and requires

  * the id to resolve to the named message, as an extended frame;
  * exactly the expected signals to be decoded (none missing, none extra), each equal to the
    expected physical value within 1e-9 relative;
  * every VAL_ name given under "choices" to match the firmware's enum variant name;
  * cantools' *encoding* of the expected values to reproduce the firmware's bytes exactly (raw
    extremes outside a signal's documented [min|max] are encoded too, and listed in a note).

Finally every message, every multiplexer value (VAL_ of each multiplexer) and every signal of the
DBC must have been exercised at least once. Prints a summary; exits 1 on any mismatch.

Usage: cargo run -q -p shovel-firmware --example dbc_vectors | python tests/python/check_dbc.py [DBC]
"""

import json
import math
import os
import sys

import cantools

REL_TOL = 1e-9


def default_dbc():
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.normpath(os.path.join(here, "..", "..", "firmware", "shovel-daq.dbc"))


def close(decoded, expected):
    if isinstance(decoded, (int, float)) and isinstance(expected, (int, float)):
        return math.isclose(float(decoded), float(expected), rel_tol=REL_TOL, abs_tol=0.0)
    return False


def main(argv):
    path = argv[1] if len(argv) > 1 else default_dbc()
    try:
        db = cantools.database.load_file(path, strict=True)
    except Exception as e:  # cantools wraps parse and consistency errors in several types
        print(f"check_dbc: cannot load {path}: {e}")
        return 1
    failures = []
    seen_messages = set()
    seen_signals = {}  # message name -> set of signal names decoded
    seen_mux = {}  # (message name, multiplexer signal) -> set of values
    vectors = 0
    beyond_range = set()  # raw extremes outside the DBC's documented [min|max]; informative only

    def fail(lineno, text):
        failures.append(f"line {lineno}: {text}")

    for lineno, line in enumerate(sys.stdin, 1):
        line = line.strip()
        if not line:
            continue
        try:
            vec = json.loads(line)
            frame_id = int(vec["id"])
            data = bytes.fromhex(vec["data"])
            expected = vec["expected"]
        except (ValueError, KeyError, TypeError) as e:
            fail(lineno, f"not a vector ({e}): {line[:80]}")
            continue
        vectors += 1
        try:
            msg = db.get_message_by_frame_id(frame_id)
        except KeyError:
            fail(lineno, f"id {frame_id:08X} is not in the DBC")
            continue
        name = vec.get("name", msg.name)
        if msg.name != name:
            fail(lineno, f"id {frame_id:08X} is {msg.name} in the DBC, {name} in the firmware")
        if not msg.is_extended_frame:
            fail(lineno, f"{msg.name} is not an extended frame in the DBC")
        seen_messages.add(msg.name)
        try:
            decoded = msg.decode(data, decode_choices=False, scaling=True)
        except Exception as e:  # cantools raises several types for undecodable frames
            fail(lineno, f"{msg.name}: cantools cannot decode {vec['data']}: {e}")
            continue
        seen_signals.setdefault(msg.name, set()).update(decoded)
        for sig in msg.signals:
            if sig.is_multiplexer and sig.name in decoded:
                seen_mux.setdefault((msg.name, sig.name), set()).add(decoded[sig.name])
        missing = sorted(set(expected) - set(decoded))
        extra = sorted(set(decoded) - set(expected))
        if missing:
            fail(lineno, f"{msg.name} {vec['data']}: DBC lacks signals {missing}")
        if extra:
            fail(lineno, f"{msg.name} {vec['data']}: DBC decodes signals the firmware does not send: {extra}")
        for sig, want in expected.items():
            if sig in decoded and not close(decoded[sig], want):
                fail(lineno, f"{msg.name}.{sig} {vec['data']}: DBC gives {decoded[sig]!r}, firmware {want!r}")
        choices = vec.get("choices", {})
        if choices:
            named = msg.decode(data, decode_choices=True, scaling=True)
            for sig, want in choices.items():
                got = str(named.get(sig))
                if got != want:
                    fail(lineno, f"{msg.name}.{sig} {vec['data']}: VAL_ name {got!r}, firmware variant {want!r}")
        for sig, want in expected.items():
            s = msg.get_signal_by_name(sig) if sig in decoded else None
            slack = REL_TOL * abs(want)  # 524287 * 0.05 is 26214.350000000002 in binary
            if s is not None and ((s.minimum is not None and want < s.minimum - slack) or
                                  (s.maximum is not None and want > s.maximum + slack)):
                beyond_range.add(f"{msg.name}.{sig}={want}")
        if not missing:
            try:
                # strict=False: raw extremes beyond the documented range must still encode identically.
                encoded = msg.encode(expected, scaling=True, padding=False, strict=False)
                if bytes(encoded) != data:
                    fail(lineno, f"{msg.name}: cantools encodes {bytes(encoded).hex().upper()}, firmware {vec['data']}")
            except Exception as e:
                fail(lineno, f"{msg.name}: cantools cannot encode {expected}: {e}")

    # Coverage: every message, multiplexer value and signal exercised.
    for msg in db.messages:
        if msg.name not in seen_messages:
            failures.append(f"coverage: message {msg.name} has no vector")
            continue
        untested = sorted({s.name for s in msg.signals} - seen_signals.get(msg.name, set()))
        if untested:
            failures.append(f"coverage: {msg.name} signals without a vector: {untested}")
        for sig in msg.signals:
            if sig.is_multiplexer:
                values = set(msg.get_signal_by_name(sig.name).choices or {})
                if not values:
                    values = {i for s in msg.signals for i in (s.multiplexer_ids or [])}
                left = sorted(values - seen_mux.get((msg.name, sig.name), set()))
                if left:
                    failures.append(f"coverage: {msg.name}.{sig.name} values without a vector: {left}")

    if vectors == 0:
        failures.append("no vectors on stdin")
    n_sig = sum(len(m.signals) for m in db.messages)
    print(
        f"check_dbc: {vectors} vectors, {len(seen_messages)}/{len(db.messages)} messages, "
        f"{sum(len(v) for v in seen_signals.values())}/{n_sig} signals, {len(failures)} failures ({path})"
    )
    if beyond_range:
        print(f"  note: values outside the DBC's documented range (decoded as sent): {sorted(beyond_range)}")
    for f in failures:
        print(f"  FAIL {f}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
