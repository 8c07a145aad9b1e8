#!/usr/bin/env bash
# Many stations, one history: two batches from two stations (--station A and B) run at the same
# time into one database, and every lens is there exactly once; a station killed (SIGKILL) halfway
# and restarted finishes without a duplicate; a lens another station checked into a shared output
# folder is skipped by its hashes. Run with "sqlite" (one SQLite file on this machine) or
# "postgres" (a throwaway PostgreSQL server: initdb into a temporary folder as an unprivileged
# user, listening on a Unix socket in /tmp and on 127.0.0.1 only, on a free port; stopped whatever
# happens). The postgres run also checks that a password never shows: not in a message, an output
# or a history row, from the URL or from PGPASSFILE; and that the station's database user needs
# only the rights docs/batch.md lists. Issue 32 (postgres): history init's two roles checked as
# each user, the server stopped mid-batch and restarted (no row lost or doubled), TLS with
# sslmode=verify-full against a self-signed certificate (openssl); both: the chain verifies after
# the kill. Skips (exit 77) only when the PostgreSQL binaries are absent.
#
# usage: stations_test.sh LENSQC sqlite|postgres
set -uo pipefail
lensqc="$(realpath "$1")"
mode="$2"
here="$(realpath "$(dirname "$0")")"
fail() { echo "FAIL: $*"; exit 1; }

pgbin=""
if [[ $mode == postgres ]]; then
  for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
    [[ -x $d/initdb && -x $d/pg_ctl && -x $d/psql ]] && { pgbin=$d; break; }
  done
  if [[ -z $pgbin ]]; then
    echo "SKIP: no PostgreSQL server binaries (initdb, pg_ctl, psql under /usr/lib/postgresql/*/bin);"
    echo "      scripts/install-deps.sh installs postgresql-15"
    exit 77
  fi
elif [[ $mode != sqlite ]]; then
  fail "usage: stations_test.sh LENSQC sqlite|postgres"
fi
command -v sqlite3 > /dev/null || [[ $mode == postgres ]] || fail "the sqlite3 command is needed (Debian sqlite3)"

dir="$(mktemp -d /tmp/lensqc-stations.XXXXXX)"
chmod 755 "$dir"
pg_started=0
cleanup() {
  if [[ $pg_started == 1 ]]; then
    as_pg "$pgbin/pg_ctl" -D "$dir/pgdata" -m immediate -w stop > /dev/null 2>&1
  fi
  rm -rf "$dir"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

# The server runs as an unprivileged user: "nobody" when this runs as root (as CI does).
as_pg() {
  if [[ $(id -u) == 0 ]]; then runuser -u nobody -- "$@"; else "$@"; fi
}

# Six measurements of one toric design; the lenses of a station reuse them under their own ids.
for s in 1 2 3 4 5 6; do
  "$lensqc" make-sample --kind toric --out "$dir/in/s$s" --seed "$s" --step-mm 2 \
    --aperture-mm 30 --blank-mm 40 --no-iges --quiet || fail "make-sample"
done
manifest() {  # manifest FILE PREFIX COUNT
  { echo "lens_id,design,measured"
    for i in $(seq -w 1 "$3"); do echo "$2$i,in/s1/design.step,in/s$(( (10#$i - 1) % 6 + 1 ))/measured.xyz"; done
  } > "$1"
}
manifest "$dir/a.csv" A 8
manifest "$dir/b.csv" B 8
manifest "$dir/k.csv" K 10
manifest "$dir/c.csv" C 8
manifest "$dir/p.csv" P 2

secret="St4tion-S3cret"
if [[ $mode == postgres ]]; then
  mkdir -p "$dir/pgdata" "$dir/sock"
  chown nobody "$dir/pgdata" "$dir/sock" 2> /dev/null || true
  port=""
  for try in $(seq 1 50); do
    p=$(( 20000 + RANDOM % 40000 ))
    (exec 3<> "/dev/tcp/127.0.0.1/$p") 2> /dev/null || { port=$p; break; }
  done
  [[ -n $port ]] || fail "no free port"
  cd /tmp || fail "cd /tmp"  # the server's user may not enter the caller's folder
  as_pg "$pgbin/initdb" -D "$dir/pgdata" -U lensqc_admin --auth-local=trust \
    --auth-host=scram-sha-256 > "$dir/initdb.log" 2>&1 || fail "initdb: $(tail -5 "$dir/initdb.log")"
  as_pg "$pgbin/pg_ctl" -D "$dir/pgdata" -l "$dir/sock/server.log" -w -t 30 \
    -o "-c listen_addresses=127.0.0.1 -p $port -k $dir/sock -c fsync=off" start > /dev/null \
    || fail "the server did not start: $(cat "$dir/sock/server.log" 2>/dev/null | tail -5)"
  pg_started=1
  sql() { "$pgbin/psql" -X -q -At -v ON_ERROR_STOP=1 -h "$dir/sock" -p "$port" -U lensqc_admin "$@"; }
  # The owner creates the tables on first use; stations get only what docs/batch.md lists.
  sql -d postgres -c "CREATE ROLE lensqc_owner LOGIN PASSWORD 'Own3r-S3cret'" \
    -c "CREATE ROLE lensqc_station LOGIN PASSWORD '$secret'" \
    -c "CREATE DATABASE lab OWNER lensqc_owner" || fail "roles"
  sql -d lab -c "REVOKE ALL ON DATABASE lab FROM PUBLIC" \
    -c "GRANT CONNECT ON DATABASE lab TO lensqc_station" \
    -c "GRANT USAGE ON SCHEMA public TO lensqc_station" \
    -c "ALTER DEFAULT PRIVILEGES FOR ROLE lensqc_owner IN SCHEMA public GRANT SELECT, INSERT ON TABLES TO lensqc_station" \
    -c "ALTER DEFAULT PRIVILEGES FOR ROLE lensqc_owner IN SCHEMA public GRANT USAGE ON SEQUENCES TO lensqc_station" \
    || fail "grants"
  owner_db="postgresql://lensqc_owner:Own3r-S3cret@127.0.0.1:$port/lab?sslmode=disable"
  db="postgresql://lensqc_station:$secret@127.0.0.1:$port/lab?sslmode=disable&connect_timeout=10"
  # A station before the owner set the tables up: refused, saying why, password masked.
  "$lensqc" batch --manifest "$dir/a.csv" --out "$dir/early" --db "$db" --probe-radius 1 \
    --station A > "$dir/early.out" 2> "$dir/early.err" && fail "a station created the tables"
  grep -q "needs CREATE" "$dir/early.err" || fail "first use without rights: $(cat "$dir/early.err")"
  # The owner's first batch creates the tables (one lens, not counted below).
  manifest "$dir/setup.csv" S 1
  "$lensqc" batch --manifest "$dir/setup.csv" --out "$dir/setup" --db "$owner_db" --probe-radius 1 \
    --quiet > /dev/null || fail "the owner's first batch"
  extra_rows=1  # that lens's row, of no station
  rows() { sql -d lab -c "SELECT count(*) FROM checks WHERE station = '$1'"; }
  lens_counts() { sql -d lab -c "SELECT lens_id || ' ' || count(*) FROM checks WHERE station = '$1' GROUP BY lens_id ORDER BY lens_id"; }
  dump() { sql -d lab -c "COPY checks TO STDOUT"; }
else
  db="$dir/shared/history.sqlite"
  rows() { sqlite3 "$db" "SELECT count(*) FROM checks WHERE station = '$1'"; }
  lens_counts() { sqlite3 "$db" "SELECT lens_id || ' ' || count(*) FROM checks WHERE station = '$1' GROUP BY lens_id ORDER BY lens_id"; }
  dump() { sqlite3 "$db" "SELECT * FROM checks"; }
fi

# Every lens of PREFIX (COUNT of them) is in the history exactly once, from STATION.
expect_once() {  # expect_once STATION PREFIX COUNT
  local got want
  got="$(lens_counts "$1" | grep "^$2")"
  want="$(for i in $(seq -w 1 "$3"); do echo "$2$i 1"; done)"
  [[ $got == "$want" ]] || fail "station $1: lens counts differ from once each: $(diff <(echo "$want") <(echo "$got") | tr '\n' ' ')"
}

cd "$dir" || fail "cd"
run() {  # run NAME STATION MANIFEST OUT [more options]: the batch in the background
  local name=$1 station=$2 m=$3 out=$4
  shift 4
  "$lensqc" batch --manifest "$m" --out "$out" --db "$db" --probe-radius 1 --jobs 1 \
    --station "$station" --operator "op $station" "$@" > "$dir/$name.out" 2> "$dir/$name.err" &
}

# 1. Two stations at once.
t0=$(date +%s%N)
run a A a.csv out-a; pa=$!
run b B b.csv out-b; pb=$!
wait $pa; ra=$?
wait $pb; rb=$?
t1=$(date +%s%N)
[[ $ra == 0 && $rb == 0 ]] || fail "concurrent batches: exit codes $ra $rb: $(cat a.err b.err | tail -5)"
grep -q "8 checked, 0 skipped" a.out || fail "station A: $(cat a.out)"
grep -q "8 checked, 0 skipped" b.out || fail "station B: $(cat b.out)"
expect_once A A 8
expect_once B B 8
[[ $(rows A) == 8 && $(rows B) == 8 ]] || fail "rows: A $(rows A), B $(rows B)"
echo "two stations at once ($mode): 8 + 8 lenses, every one recorded once, $(( (t1 - t0) / 1000000 )) ms"

# 2. Station A killed halfway (while B writes too) and restarted.
run c B c.csv out-c; pc=$!
run k A k.csv out-k; pk=$!
for i in $(seq 1 600); do
  [[ $(rows A) -ge 12 ]] && break  # 8 from step 1 and 4 of these 10
  kill -0 $pk 2> /dev/null || break
  sleep 0.1
done
kill -KILL $pk 2> /dev/null || fail "station A finished before it could be killed"
wait $pk 2> /dev/null
before=$(( $(rows A) - 8 ))
(( before >= 4 && before < 10 )) || fail "killed with $before of 10 rows"
wait $pc || fail "station B's batch beside the killed one: $(tail -3 c.err)"
run k2 A k.csv out-k; wait $! || fail "restart: $(tail -5 k2.err)"
grep -q "$(( 10 - before )) checked, $before skipped" k2.out || fail "restart: $(cat k2.out)"
expect_once A K 10
expect_once B C 8
echo "killed after $before of 10 lenses, restarted: $(( 10 - before )) checked, $before skipped, no duplicate"

# 3. Skip by hashes across stations: B on A's lenses in A's (shared) output folder records nothing.
total_before=$(( $(rows A) + $(rows B) ))
run again B a.csv out-a; wait $! || fail "station B on A's lenses: $(tail -3 again.err)"
grep -q "0 checked, 8 skipped" again.out || fail "station B did not skip A's lenses: $(cat again.out)"
[[ $(( $(rows A) + $(rows B) )) == "$total_before" ]] || fail "skipped lenses added rows"
grep -q '"station": "A"' out-a/summary.json || fail "the skipped lenses' summary lost who checked them"

# 4. Issue 32: the chain verifies after two stations at once and one killed (SIGKILL) halfway.
"$lensqc" history verify --db "$db" > verify.out 2> verify.err || fail "chain: $(cat verify.out verify.err)"
grep -q ": $(( $(rows A) + $(rows B) + ${extra_rows:-0} )) rows verified" verify.out || fail "chain: $(cat verify.out)"
echo "chain verified after two stations at once and a SIGKILL: $(cut -d: -f2- verify.out | cut -c1-40)"

if [[ $mode == postgres ]]; then
  # Issue 32: history init sets up a database with the two roles' grants; a station (a member of
  # the station role) records and may neither change nor delete a row; a reader only reads.
  sql -d postgres -c "ALTER ROLE lensqc_owner CREATEROLE" \
    -c "CREATE DATABASE least OWNER lensqc_owner" || fail "least: database"
  least_owner="postgresql://lensqc_owner:Own3r-S3cret@127.0.0.1:$port/least?sslmode=disable"
  "$lensqc" history init --db "$least_owner" --station-role lab_station --reader-role lab_reader \
    > init.out 2> init.err || fail "history init: $(cat init.err)"
  grep -q "lab_station: SELECT, INSERT; lab_reader: SELECT; created role lab_station; created role lab_reader" init.out \
    || fail "history init: $(cat init.out)"
  grep -q "Own3r-S3cret" init.out init.err && fail "history init shows the password"
  "$lensqc" history init --db "$least_owner" --station-role lab_station --reader-role lab_reader \
    > init2.out 2>&1 || fail "history init again: $(cat init2.out)"
  sql -d postgres -c "CREATE ROLE st1 LOGIN PASSWORD 'St1-Passw0rd' IN ROLE lab_station" \
    -c "CREATE ROLE rd1 LOGIN PASSWORD 'Rd1-Passw0rd' IN ROLE lab_reader" || fail "least: users"
  st1="postgresql://st1:St1-Passw0rd@127.0.0.1:$port/least?sslmode=disable"
  rd1="postgresql://rd1:Rd1-Passw0rd@127.0.0.1:$port/least?sslmode=disable"
  as_user() {  # as_user USER PASSWORD SQL: psql over TCP as that user; prints the error
    PGPASSWORD="$2" "$pgbin/psql" -X -q -At -v ON_ERROR_STOP=1 -h 127.0.0.1 -p "$port" -U "$1" -d least -c "$3" 2>&1
  }
  "$lensqc" batch --manifest p.csv --out out-least --db "$st1" --probe-radius 1 --quiet \
    --station L > least.out 2> least.err || fail "a station of the role: $(cat least.err)"
  "$lensqc" disposition --db "$st1" --lens-id P1 --decision recheck --reason "scratch seen" \
    --operator "op L" > least-d.out 2>&1 || fail "a station's disposition: $(cat least-d.out)"
  for stmt in "UPDATE checks SET verdict = 'pass'" "DELETE FROM checks" "DELETE FROM dispositions" \
      "UPDATE dispositions SET decision = 'accept'" "TRUNCATE checks" "DROP TABLE checks"; do
    as_user st1 St1-Passw0rd "$stmt" > /dev/null && fail "a station may: $stmt"
  done
  for stmt in "INSERT INTO dispositions (check_id, check_sha256, lens_id, decision, reason, operator_name, decided_utc, lensqc_version, prev_sha256, row_sha256) VALUES (1, '', '', 'accept', '', '', '', '', '', '')" \
      "UPDATE checks SET verdict = 'pass'" "DELETE FROM checks"; do
    as_user rd1 Rd1-Passw0rd "$stmt" > /dev/null && fail "a reader may: $stmt"
  done
  [[ $(as_user rd1 Rd1-Passw0rd "SELECT count(*) FROM checks") == 2 ]] || fail "a reader cannot read"
  "$lensqc" trend --db "$rd1" --out trend-least > trend-least.out 2>&1 || fail "a reader's trend: $(cat trend-least.out)"
  "$lensqc" history verify --db "$rd1" > least-v.out 2>&1 || fail "a reader's verify: $(cat least-v.out)"
  grep -q "2 rows verified.*1 dispositions verified" least-v.out || fail "least: $(cat least-v.out)"
  "$lensqc" batch --manifest p.csv --out out-least-rd --db "$rd1" --probe-radius 1 --quiet --force \
    > least-rd.out 2> least-rd.err && fail "a reader recorded a check"
  grep -q "permission denied" least-rd.err || fail "a reader's batch: $(cat least-rd.err)"
  grep -qE "St1-Passw0rd|Rd1-Passw0rd|Own3r-S3cret" ./*.out ./*.err && fail "a password shows"
  echo "history init: stations SELECT and INSERT only, readers SELECT only (checked as each user)"
  # The chain names a row an administrator changed behind lensqc's back.
  sql -d least -c "UPDATE checks SET reason = 'edited' WHERE id = 2" || fail "tamper"
  "$lensqc" history verify --db "$rd1" > least-t.out 2>&1 && fail "a changed row verified"
  grep -q "row 2 was changed after it was recorded" least-t.out || fail "tampered: $(cat least-t.out)"

  # Issue 32 fault: the server stopped in the middle of a batch (fast shutdown: the connection
  # ends) and started again 2 s later. The batch connects again (a back-off, up to 30 s) and goes
  # on: the row in flight is looked for on the new connection before it is written again (its
  # commit may have arrived). The batch ends with exit 0; every lens is there once (none lost,
  # none doubled) and the chain verifies; the password shows in no message.
  manifest "$dir/r.csv" R 10
  "$lensqc" batch --manifest r.csv --out out-r --db "$db" --probe-radius 1 --jobs 1 --station R \
    > r.out 2> r.err &
  pr=$!
  for i in $(seq 1 600); do [[ $(rows R) -ge 3 ]] && break; sleep 0.05; done
  as_pg "$pgbin/pg_ctl" -D "$dir/pgdata" -m fast -w stop > /dev/null || fail "server stop"
  before=$(ls out-r/lenses 2> /dev/null | wc -l)
  sleep 2
  as_pg "$pgbin/pg_ctl" -D "$dir/pgdata" -l "$dir/sock/server.log" -w -t 30 \
    -o "-c listen_addresses=127.0.0.1 -p $port -k $dir/sock -c fsync=off" start > /dev/null \
    || fail "the server did not start again"
  wait $pr || fail "batch across a server restart: exit $?: $(tail -3 r.err)"
  grep -q "connecting again" r.err || fail "batch across a server restart: no reconnection: $(cat r.err)"
  grep -q "connected again" r.err || fail "batch across a server restart: $(cat r.err)"
  grep -qF "$secret" r.err && fail "the password shows in the reconnection message"
  expect_once R R 10
  "$lensqc" history verify --db "$db" > r-v.out 2>&1 || fail "chain after the server restart: $(cat r-v.out)"
  lost_in=$(grep -m1 -oE "cannot (record lens '[^']*'|query the history)" r.err)
  echo "fault: server stopped for 2 s with $before of 10 lens folders written (lost in: $lost_in);" \
    "the batch connected again and finished (exit 0): 10 rows, lost 0, doubled 0, chain verified"

  # Issue 32 fault: kill -9 of a station the moment a lens's outputs are complete, as its row is
  # being written (kill_when_file.py), 3 times: the chain verifies after each, the lens killed
  # before its row is checked again by the next run, every lens has one row at the end.
  manifest "$dir/w.csv" W 8
  unrecorded=0
  for k in 1 2 3; do
    got=$(python3 "$here/kill_when_file.py" "out-w/lenses/W$(( 2 * k ))/result.json" "$lensqc" \
      batch --manifest w.csv --out out-w --db "$db" --probe-radius 1 --jobs 1 --station W --quiet)
    [[ $got == killed ]] || fail "PostgreSQL kill $k: not killed ($got)"
    "$lensqc" history verify --db "$db" > "w$k.out" 2>&1 || fail "chain after kill $k: $(cat "w$k.out")"
    [[ $(sql -d lab -c "SELECT count(*) FROM checks WHERE lens_id = 'W$(( 2 * k ))'") == 0 ]] \
      && unrecorded=$(( unrecorded + 1 ))
  done
  "$lensqc" batch --manifest w.csv --out out-w --db "$db" --probe-radius 1 --jobs 1 --station W \
    --quiet > w.out 2>&1 || fail "resume after the kills: $(tail -3 w.out)"
  expect_once W W 8
  "$lensqc" history verify --db "$db" > w-v.out 2>&1 || fail "chain after the kills: $(cat w-v.out)"
  echo "fault: kill -9 at the history write (PostgreSQL): faults injected 3 ($unrecorded between" \
    "the outputs and the row), rows lost 0, rows doubled 0, chains verified 4"

  # Issue 32 fault: kill -9 of lensqc watch the same way, as PW2's row is written (PostgreSQL);
  # restarted, it finds PW2.xyz still in its folder (moved to done/ only after its row) and
  # checks it: every file once, the chain verifying after the kill and at the end.
  mkdir -p hot-pw
  for i in 1 2 3; do cp in/s$i/measured.xyz "hot-pw/PW$i.xyz"; done
  watch=("$lensqc" watch hot-pw --design in/s1/design.step --out out-pw --db "$db" --station PW
    --probe-radius 1 --settle-s 0 --quiet)
  got=$(python3 "$here/kill_when_file.py" out-pw/lenses/PW2/result.json "${watch[@]}")
  [[ $got == killed ]] || fail "watch on PostgreSQL: not killed ($got)"
  "$lensqc" history verify --db "$db" > pw1.out 2>&1 || fail "chain after the watch's kill: $(cat pw1.out)"
  pw_between=$(sql -d lab -c "SELECT (count(*) = 0)::int FROM checks WHERE station = 'PW' AND lens_id = 'PW2'")
  "${watch[@]}" > pw.out 2>&1 &
  wpid=$!
  for t in $(seq 1 600); do [[ $(ls hot-pw/done 2> /dev/null | wc -l) == 3 ]] && break; sleep 0.1; done
  kill -TERM "$wpid"; wait "$wpid" || fail "the restarted watch: $(tail -3 pw.out)"
  expect_once PW PW 3
  "$lensqc" history verify --db "$db" > pw2.out 2>&1 || fail "chain after the watch: $(cat pw2.out)"
  echo "fault: kill -9 of watch at the history write (PostgreSQL): faults injected 1 (between the" \
    "outputs and the row: $pw_between), restarted: rows lost 0, rows doubled 0, chains verified 2"

  # Two owners' first batches at once on an empty database: one sets the tables up, the other
  # waits for it (an advisory lock) and writes into them.
  sql -d postgres -c "CREATE DATABASE fresh OWNER lensqc_owner" || fail "second database"
  fresh_db="postgresql://lensqc_owner:Own3r-S3cret@127.0.0.1:$port/fresh?sslmode=disable"
  "$lensqc" batch --manifest p.csv --out out-fresh-1 --db "$fresh_db" --probe-radius 1 --quiet \
    --station F1 > fresh1.out 2> fresh1.err &
  pf=$!
  "$lensqc" batch --manifest p.csv --out out-fresh-2 --db "$fresh_db" --probe-radius 1 --quiet \
    --station F2 > fresh2.out 2> fresh2.err || fail "first use at once: $(cat fresh2.err)"
  wait $pf || fail "first use at once: $(cat fresh1.err)"
  [[ $(sql -d fresh -c "SELECT count(*) FROM checks") == 4 ]] || fail "first use at once: rows"
  [[ $(sql -d fresh -c "SELECT count(*) || ' ' || max(version) FROM lensqc_schema") == "1 6" ]] \
    || fail "first use at once: schema version rows"
  # A history of an older schema (4: no design_geometry_sha256, nor the chain of 6) is migrated
  # by the first writer: the columns added with their defaults, every row kept and chained (the
  # chain starts at the migration), the new version recorded.
  sql -d fresh -c "ALTER TABLE checks DROP COLUMN design_geometry_sha256" \
    -c "ALTER TABLE checks DROP COLUMN outputs_json, DROP COLUMN chain_schema, DROP COLUMN prev_sha256, DROP COLUMN row_sha256" \
    -c "DROP TABLE dispositions" \
    -c "DELETE FROM lensqc_schema" -c "INSERT INTO lensqc_schema (version) VALUES (4)" \
    || fail "schema 4 by hand"
  "$lensqc" batch --manifest p.csv --out out-fresh-3 --db "$fresh_db" --probe-radius 1 --quiet \
    --station F3 --force > fresh3.out 2> fresh3.err || fail "schema 4 migrated: $(cat fresh3.err)"
  [[ $(sql -d fresh -c "SELECT count(*) FROM checks") == 6 ]] || fail "schema 4 migrated: rows"
  [[ $(sql -d fresh -c "SELECT max(version) FROM lensqc_schema") == 6 ]] \
    || fail "schema 4 migrated: version"
  "$lensqc" history verify --db "$fresh_db" > fresh-v.out 2>&1 || fail "schema 4 migrated: chain: $(cat fresh-v.out)"
  grep -q ": 6 rows verified" fresh-v.out || fail "schema 4 migrated: chain: $(cat fresh-v.out)"
  [[ $(sql -d fresh -c "SELECT count(*) FROM checks WHERE design_geometry_sha256 = ''") == 4 ]] \
    || fail "schema 4 migrated: the old rows' geometry hash is empty"
  # The password never shows, from the URL or from PGPASSFILE.
  printf '127.0.0.1:%s:lab:lensqc_station:%s\n' "$port" "$secret" > "$dir/pgpass"
  chmod 600 "$dir/pgpass"
  PGPASSFILE="$dir/pgpass" "$lensqc" batch --manifest p.csv --out out-passfile --probe-radius 1 \
    --db "postgresql://lensqc_station@127.0.0.1:$port/lab?sslmode=disable" --station P \
    > passfile.out 2> passfile.err || fail "PGPASSFILE: $(cat passfile.err)"
  expect_once P P 2
  # A wrong password, a host that does not answer, an sslmode the server cannot meet: each
  # error shows the URL with the password masked, and libpq's reason.
  bad() {  # bad NAME URL MESSAGE_PART SECRET
    "$lensqc" batch --manifest a.csv --out "out-$1" --db "$2" --probe-radius 1 > "$1.out" 2> "$1.err"
    [[ $? == 2 ]] || fail "$1: expected exit 2"
    grep -qF -- "$3" "$1.err" || fail "$1: stderr lacks '$3': $(cat "$1.err")"
    grep -qF -- "$4" "$1.out" "$1.err" && fail "$1: the password shows: $(cat "$1.err")"
    grep -rqF -- "$4" "out-$1" 2> /dev/null && fail "$1: the password is in an output"
    true
  }
  bad wrongpw "postgresql://lensqc_station:Wr0ng-Passw0rd@127.0.0.1:$port/lab?sslmode=disable" \
    "postgresql://***@127.0.0.1:$port/lab?sslmode=disable" Wr0ng-Passw0rd
  grep -q "password authentication failed" wrongpw.err || fail "wrong password: $(cat wrongpw.err)"
  closed=$(( port == 65535 ? port - 1 : port + 1 ))
  bad nohost "postgresql://lensqc_station:$secret@127.0.0.1:$closed/lab?connect_timeout=3" \
    "postgresql://***@127.0.0.1:$closed/lab" "$secret"
  bad sslmode "postgresql://lensqc_station:$secret@127.0.0.1:$port/lab?sslmode=require" \
    "sslmode=require" "$secret"
  grep -qi "ssl" sslmode.err || fail "sslmode did not reach libpq: $(cat sslmode.err)"
  bad param "postgresql://lensqc_station@127.0.0.1:$port/lab?sslmode=disable&password=Param-Passw0rd" \
    "password=***" Param-Passw0rd
  # Nowhere: not in stdout or stderr of any run, an output file or a history row.
  grep -rlF -- "$secret" ./*.out ./*.err out-* 2> /dev/null && fail "the password is written above"
  dump | grep -qF -- "$secret" && fail "the password is in a history row"
  grep -q "history postgresql://\*\*\*@127.0.0.1:$port/lab" a.out \
    || fail "the batch's summary line does not show the masked URL: $(cat a.out)"
  grep -q "\"history\": \"postgresql://\*\*\*@" out-a/summary.json \
    || fail "summary.json does not show the masked URL"
  echo "password masked in every message, output and row (URL, password= and PGPASSFILE)"

  # Issue 32: TLS is libpq's own. The server restarted with a self-signed certificate (for
  # 127.0.0.1 and localhost); sslmode=verify-full with that certificate as sslrootcert connects
  # and records, with another root it is refused (the certificate named, no password shown).
  if command -v openssl > /dev/null; then
    mkdir -p "$dir/tls"
    for name in server other; do
      openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj "/CN=localhost" \
        -addext "subjectAltName=DNS:localhost,IP:127.0.0.1" -keyout "$dir/tls/$name.key" \
        -out "$dir/tls/$name.crt" > /dev/null 2>&1 || fail "openssl req"
    done
    chown nobody "$dir/tls/server.key" 2> /dev/null || true
    chmod 600 "$dir/tls/server.key"
    as_pg "$pgbin/pg_ctl" -D "$dir/pgdata" -m fast -w stop > /dev/null || fail "server stop for TLS"
    as_pg "$pgbin/pg_ctl" -D "$dir/pgdata" -l "$dir/sock/server.log" -w -t 30 \
      -o "-c listen_addresses=127.0.0.1 -p $port -k $dir/sock -c fsync=off -c ssl=on -c ssl_cert_file=$dir/tls/server.crt -c ssl_key_file=$dir/tls/server.key" \
      start > /dev/null || fail "the server did not start with TLS: $(tail -3 "$dir/sock/server.log")"
    tls="postgresql://lensqc_station:$secret@127.0.0.1:$port/lab?sslmode=verify-full&sslrootcert=$dir/tls"
    manifest "$dir/t.csv" T 2
    "$lensqc" batch --manifest t.csv --out out-tls --db "$tls/server.crt" --probe-radius 1 --quiet \
      --station T > tls.out 2> tls.err || fail "verify-full: $(cat tls.err)"
    expect_once T T 2
    "$lensqc" history verify --db "$tls/server.crt" > tls-v.out 2>&1 || fail "verify-full: $(cat tls-v.out)"
    "$lensqc" batch --manifest t.csv --out out-tls2 --db "$tls/other.crt" --probe-radius 1 \
      --quiet > tls2.out 2> tls2.err && fail "verify-full with another root connected"
    grep -qi "certificate" tls2.err || fail "another root: $(cat tls2.err)"
    grep -qF -- "$secret" tls.out tls.err tls-v.out tls2.out tls2.err && fail "the password shows (TLS)"
    echo "TLS: sslmode=verify-full with the self-signed root connects; another root refused: $(cut -c1-60 tls2.err | head -1)..."
  else
    echo "TLS not tested: no openssl command"
  fi
  # Issue 32: the station's password, given in URLs above, is in no file lensqc wrote or printed
  # (every file of the scratch folder but the server's own data and the password file made for
  # PGPASSFILE).
  leaks="$(grep -rlF --exclude-dir=pgdata --exclude=pgpass -- "$secret" "$dir" 2> /dev/null)"
  [[ -z $leaks ]] || fail "the password is in: $leaks"
fi
echo "OK ($mode)"
