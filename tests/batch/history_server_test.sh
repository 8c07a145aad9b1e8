#!/usr/bin/env bash
# Issues 27.4b and 27.6 on the command line: a PostgreSQL server that accepts and never answers
# (a python3 listener on 127.0.0.1, ending by itself within a minute). trend ends at the
# connect timeout (10 s) with exit 2 naming the server; batch given SIGTERM while it waits ends
# within a few seconds, exit 2, whether the server is silent from the start or answers the
# start-up and then no statement. A password holding an '@' never shows, in no part.
set -uo pipefail
lensqc="$(realpath "$1")"
dir="$(mktemp -d)"
pids=()
trap 'for p in "${pids[@]}"; do kill "$p" 2> /dev/null; done; rm -rf "$dir"' EXIT
cd "$dir"
cat > mute.py <<'PY'
import socket, struct, sys, threading, time
mode = sys.argv[1]
s = socket.socket(); s.bind(("127.0.0.1", 0)); s.listen(16)
print(s.getsockname()[1], flush=True)
held = []
def serve(c):
    held.append(c)
    while mode == "stall":
        n, code = struct.unpack("!II", c.recv(8, socket.MSG_WAITALL))
        c.recv(n - 8, socket.MSG_WAITALL) if n > 8 else None
        if code == 80877103: c.sendall(b"N"); continue
        c.sendall(b"R" + struct.pack("!II", 8, 0) + b"Z" + struct.pack("!I", 5) + b"I"); return
s.settimeout(0.2); end = time.time() + 60
while time.time() < end:
    try: threading.Thread(target=serve, args=(s.accept()[0],), daemon=True).start()
    except socket.timeout: pass
PY
listen() {  # mode -> port in $port
  rm -f port.txt
  python3 mute.py "$1" > port.txt & pids+=($!)
  for _ in $(seq 100); do [[ -s port.txt ]] && break; sleep 0.05; done
  port=$(cat port.txt)
}
"$lensqc" make-sample --kind sphere --out in/s1 --step-mm 2 --aperture-mm 30 --blank-mm 40 --no-iges --quiet
printf 'lens_id,design,measured\nL1,in/s1/design.step,in/s1/measured.xyz\n' > m.csv
fails=0
listen silent
start=$SECONDS
"$lensqc" trend --db "postgresql://qc:SEC@RETPW@127.0.0.1:$port/lab" --out t > t.out 2> t.err
rc=$?
took=$((SECONDS - start))
[[ $rc -eq 2 && $took -le 14 ]] || { echo "FAIL: trend exit $rc after $took s"; fails=$((fails + 1)); }
grep -qF "no answer within 10 s (connect_timeout) from the server 127.0.0.1:$port" t.err \
  || { echo "FAIL: trend's message: $(cat t.err)"; fails=$((fails + 1)); }
for part in SEC RETPW //qc; do
  grep -qF "$part" t.err && { echo "FAIL: '$part' shows: $(cat t.err)"; fails=$((fails + 1)); }
done
echo "  ok (trend, ${took} s): $(cat t.err)"
for mode in silent stall; do
  listen "$mode"
  "$lensqc" batch --manifest m.csv --out "b-$mode" --quiet \
    --db "postgresql://qc:SEC@RETPW@127.0.0.1:$port/lab?sslmode=disable" > "b-$mode.out" 2> "b-$mode.err" &
  pid=$!
  sleep 1
  kill -TERM "$pid"
  start=$SECONDS
  for _ in $(seq 100); do kill -0 "$pid" 2> /dev/null || break; sleep 0.1; done
  took=$((SECONDS - start))
  if kill -0 "$pid" 2> /dev/null; then
    echo "FAIL ($mode): batch still running 10 s after SIGTERM"; kill -KILL "$pid"; fails=$((fails + 1)); continue
  fi
  wait "$pid"; rc=$?
  [[ $rc -eq 2 ]] || { echo "FAIL ($mode): batch exit $rc after SIGTERM"; fails=$((fails + 1)); }
  grep -qF "stopped (SIGTERM or Ctrl-C)" "b-$mode.err" && grep -qF "127.0.0.1:$port" "b-$mode.err" \
    || { echo "FAIL ($mode): batch's message: $(cat "b-$mode.err")"; fails=$((fails + 1)); }
  grep -qE "SEC|RETPW" "b-$mode.err" "b-$mode.out" && { echo "FAIL ($mode): the password shows"; fails=$((fails + 1)); }
  echo "  ok (batch, $mode, ended ${took} s after SIGTERM): $(cat "b-$mode.err")"
done
[[ $fails -eq 0 ]] || exit 1
echo "PASS: a server that never answers: bounded waits, SIGTERM ends batch, no password shown"
