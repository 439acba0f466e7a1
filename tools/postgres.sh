#!/usr/bin/env sh
# A PostgreSQL cluster of the tests' own, from Debian's `postgresql` package, on 127.0.0.1.
#
#   tools/postgres.sh start DIR PORT [OWNER_PID]   initdb DIR/data, start it on PORT, print its URL
#   tools/postgres.sh stop DIR                     stop it (by its postmaster's process id)
#
# The cluster trusts local connections (user `postgres`, no password) and listens on 127.0.0.1 only;
# its socket and logs are in DIR. As root (CI), initdb and the server run as the `postgres` user,
# which owns DIR. With OWNER_PID, a watcher stops the cluster and removes DIR once that process
# has exited (a test binary's shared cluster outlives no test run).
set -eu
bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)
if [ -z "$bin" ]; then
  echo "postgres.sh: PostgreSQL is not installed (apt-get install postgresql, or tools/test-env.sh)" >&2
  exit 1
fi
as() {
  if [ "$(id -u)" -eq 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
stop() {
  pid=$(head -n 1 "$1/data/postmaster.pid" 2>/dev/null || true)
  # SIGQUIT: immediate shutdown, as a test needs; the data is thrown away.
  [ -n "$pid" ] && kill -QUIT "$pid" 2>/dev/null || true
  for _ in $(seq 1 100); do
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || break
    sleep 0.1
  done
}
case "${1:-}" in
start)
  dir=$2 port=$3
  mkdir -p "$dir"
  [ "$(id -u)" -eq 0 ] && chown postgres "$dir"
  as "$bin/initdb" -D "$dir/data" -U postgres --auth=trust --locale=C -E UTF8 >"$dir/initdb.log" 2>&1 \
    || { cat "$dir/initdb.log" >&2; exit 1; }
  as "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 30 \
    -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c max_connections=200" start >/dev/null \
    || { cat "$dir/server.log" >&2; exit 1; }
  if [ -n "${4:-}" ]; then
    owner=$4
    (
      trap '' HUP INT
      while kill -0 "$owner" 2>/dev/null; do sleep 0.5; done
      "$0" stop "$dir"
      rm -rf "$dir"
    ) >/dev/null 2>&1 &
  fi
  echo "postgres://postgres@127.0.0.1:$port/postgres"
  ;;
stop)
  stop "$2"
  ;;
*)
  echo "usage: $0 start DIR PORT [OWNER_PID] | stop DIR" >&2
  exit 2
  ;;
esac
