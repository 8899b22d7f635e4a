"""python-can's socketcand interface joins our vbus hub, receives N frames and writes them as a
candump log (python-can's writer) for the caller to compare."""
import sys
import can

host, port, channel, n, out = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
bus = can.Bus(interface="socketcand", host=host, port=port, channel=channel)
print("ready", flush=True)
got = []
while len(got) < n:
    m = bus.recv(timeout=20)
    if m is None:
        break
    got.append(m)
bus.shutdown()
with can.Logger(out) as w:
    for m in got:
        w.on_message_received(m)
print(len(got))
