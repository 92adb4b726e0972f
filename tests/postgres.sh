#!/usr/bin/env bash
# A throw-away PostgreSQL cluster for the PostgreSQL half of the test suite (CI and developers).
#
#   bash tests/postgres.sh start DIR   # prints the URL, e.g. postgres://dgcal@127.0.0.1:55432/dgcal
#   bash tests/postgres.sh stop DIR    # stops the cluster and removes DIR
#
# `start` creates DIR, a cluster in DIR/data owned by the `postgres` system user when run as
# root (initdb refuses root) and by the current user otherwise, listening on 127.0.0.1 on the
# first free port from 55432 up, with its unix socket in DIR. Authentication is `trust`: the
# cluster is a throw-away one, reachable only from this machine. Its superuser is the role
# `dgcal`, which owns the database `dgcal` (tests create a database of their own per test).
# The URL goes to stdout (one line, nothing else) and to DIR/url; everything else to stderr.
# fsync stays on (the default): the crash tests kill processes and expect acknowledged writes
# to be there. A failed start stops whatever it started.
set -euo pipefail

FIRST_PORT=55432
PORT_TRIES=50
READY_TIMEOUT=30
# Written at start; `stop` removes only a directory that carries it (never `stop /`).
MARKER=.dgcal-test-postgres

die() {
    echo "postgres.sh: $*" >&2
    exit 1
}

usage() {
    echo "usage: bash tests/postgres.sh start|stop DIR" >&2
    exit 2
}

[ $# -eq 2 ] || usage
command=$1
dir=$2
[ -n "$dir" ] || usage

# The caller's libpq environment (PGHOST, PGPORT, PGUSER, …) must not redirect the commands
# below to another server: every one names its host, port, user and database explicitly.
unset PGHOST PGHOSTADDR PGPORT PGUSER PGDATABASE PGSERVICE PGOPTIONS PGPASSWORD
# runuser lives in /usr/sbin, which a non-login root shell (sudo, some CI runners) may lack.
PATH=$PATH:/usr/sbin:/sbin

# The server binaries: pg_ctl's directory if pg_ctl is on PATH (a developer's own build; a
# symbolic link is followed to the installation it points into), else the newest Debian/Ubuntu
# installation (/usr/lib/postgresql/<major>/bin, not on PATH there). The client tools are taken
# from the same directory, so that client and server match.
find_bin() {
    local pg_ctl newest
    if pg_ctl=$(command -v pg_ctl); then
        pg_ctl=$(readlink -f "$pg_ctl")
        dirname "$pg_ctl"
        return
    fi
    newest=$(find /usr/lib/postgresql -mindepth 3 -maxdepth 3 -path '*/bin/pg_ctl' 2>/dev/null |
        sort -V | tail -n 1)
    [ -n "$newest" ] ||
        die "no PostgreSQL server found (pg_ctl not on PATH, none in /usr/lib/postgresql/*/bin); on Debian: apt-get install postgresql"
    dirname "$newest"
}

# Tool $1 of the installation in $bin, or of PATH where that directory lacks it (a build that
# installed the server and the clients apart).
tool() {
    if [ -x "$bin/$1" ]; then
        echo "$bin/$1"
    elif command -v "$1"; then
        :
    else
        die "$1 not found in $bin or on PATH"
    fi
}

# Runs a server command as the cluster's owner: `postgres` when we are root (initdb and the
# server refuse to run as root), ourselves otherwise. Clients (psql, pg_isready) run as we are.
as_owner() {
    if [ "$(id -u)" -eq 0 ]; then
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

# Whether something listens on 127.0.0.1:$1 already. A pre-check only: the server's own bind
# decides (a port taken in between makes the start fail, and the next port is tried).
port_busy() {
    if command -v ss >/dev/null; then
        [ -n "$(ss -Hltn "sport = :$1" 2>/dev/null)" ]
    else
        # Connecting succeeds only if something listens; bash's /dev/tcp needs no tools.
        (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null
    fi
}

start() {
    bin=$(find_bin)
    # (pg_ctl is global: the EXIT trap uses it.)
    local initdb pg_isready psql
    initdb=$(tool initdb)
    pg_ctl=$(tool pg_ctl)
    pg_isready=$(tool pg_isready)
    psql=$(tool psql)
    [ ! -e "$dir/data" ] || die "$dir/data exists: stop that cluster first (bash tests/postgres.sh stop $dir)"
    mkdir -p "$dir"
    dir=$(cd "$dir" && pwd)
    # The socket's path must fit a sockaddr_un (107 bytes), port included.
    [ $((${#dir} + 17)) -le 107 ] || die "$dir is too long a path for a unix socket; use a shorter DIR"
    touch "$dir/$MARKER"
    if [ "$(id -u)" -eq 0 ]; then
        id postgres >/dev/null 2>&1 || die "running as root needs the 'postgres' system user (the Debian postgresql package creates it)"
        chown postgres: "$dir"
        runuser -u postgres -- test -w "$dir" ||
            die "the postgres user cannot write to $dir (a parent directory is closed to it?); use a DIR under /tmp"
    fi
    # The server and its tools change into their directories; a working directory they cannot
    # read (root's home, for the postgres user) only makes noise.
    cd "$dir"

    # From here on a failure stops the server if it got as far as starting.
    started=
    trap on_start_exit EXIT
    trap 'exit 130' INT TERM HUP

    # C locale: text compares and sorts byte for byte, as in SQLite (the store orders by names
    # and flight ids, and compares timestamp text).
    as_owner "$initdb" --pgdata="$dir/data" --username=dgcal --auth=trust \
        --encoding=UTF8 --locale=C >"$dir/initdb.log" 2>&1 ||
        { cat "$dir/initdb.log" >&2; die "initdb failed"; }
    # Tests open a pool per store and run in parallel: more than the default 100 connections.
    cat >>"$dir/data/postgresql.conf" <<EOF

# tests/postgres.sh
listen_addresses = '127.0.0.1'
unix_socket_directories = '$dir'
max_connections = 300
EOF

    local port=$FIRST_PORT tries=0
    while :; do
        tries=$((tries + 1))
        [ "$tries" -le "$PORT_TRIES" ] || die "no free port in $FIRST_PORT…$((FIRST_PORT + PORT_TRIES - 1))"
        if port_busy "$port"; then
            port=$((port + 1))
            continue
        fi
        # pg_ctl creates the log as the cluster's owner (a fresh one for each attempt).
        rm -f "$dir/log"
        started=1
        # -w waits until the server accepts connections (or gives up after the timeout); the
        # server's output goes to DIR/log, so it keeps no descriptor of ours (a caller reading
        # the URL through $(…) is not left waiting for the server to exit).
        if as_owner "$pg_ctl" --pgdata="$dir/data" --log="$dir/log" --options="-p $port" \
            --wait --timeout="$READY_TIMEOUT" start >&2; then
            break
        fi
        # Lost the port to someone else in between: try the next one. Anything else is fatal.
        if grep -q 'could not bind\|Address already in use\|could not create any TCP/IP sockets' "$dir/log"; then
            echo "postgres.sh: port $port is taken, trying $((port + 1))" >&2
            as_owner "$pg_ctl" --pgdata="$dir/data" --mode=immediate stop >/dev/null 2>&1 || true
            started=
            port=$((port + 1))
            continue
        fi
        cat "$dir/log" >&2
        die "the server did not start"
    done

    # pg_ctl -w already waited; pg_isready confirms over TCP, the way the tests will connect.
    local waited=0
    until "$pg_isready" --host=127.0.0.1 --port="$port" --username=dgcal --dbname=postgres \
        --timeout=1 >/dev/null; do
        waited=$((waited + 1))
        if [ "$waited" -ge "$READY_TIMEOUT" ]; then
            cat "$dir/log" >&2
            die "the server is not ready after ${READY_TIMEOUT}s"
        fi
        sleep 1
    done

    "$psql" --no-psqlrc --quiet --host=127.0.0.1 --port="$port" --username=dgcal \
        --dbname=postgres --set=ON_ERROR_STOP=1 --command='create database dgcal owner dgcal' >&2

    local url="postgres://dgcal@127.0.0.1:$port/dgcal"
    echo "$url" >"$dir/url"
    started=
    trap - EXIT INT TERM HUP
    echo "$url"
}

# The EXIT trap of a start: a start that did not finish stops the server it started (DIR stays,
# with the logs, for a look; `stop DIR` removes it).
on_start_exit() {
    local rc=$?
    if [ -n "${started:-}" ] && [ -n "${pg_ctl:-}" ]; then
        as_owner "$pg_ctl" --pgdata="$dir/data" --mode=immediate stop >/dev/null 2>&1 || true
        echo "postgres.sh: start failed; the server is stopped, logs in $dir" >&2
    fi
    exit "$rc"
}

stop() {
    [ -d "$dir" ] || return 0
    dir=$(cd "$dir" && pwd)
    [ -e "$dir/$MARKER" ] || die "$dir was not made by tests/postgres.sh start: not removing it"
    cd "$dir"
    # Only a running server is stopped: after a crash (a stale postmaster.pid) or a start that
    # failed, there is just the directory to remove. `pg_ctl status` exits 0 while it runs.
    if [ -e "$dir/data/postmaster.pid" ]; then
        bin=$(find_bin)
        pg_ctl=$(tool pg_ctl)
        if as_owner "$pg_ctl" --pgdata="$dir/data" status >/dev/null 2>&1; then
            # Fast: sessions are cut off, no checkpoint wait beyond the shutdown one. Should it
            # hang, immediate; a server that survives both keeps its directory.
            as_owner "$pg_ctl" --pgdata="$dir/data" --mode=fast --wait --timeout=30 stop >&2 ||
                as_owner "$pg_ctl" --pgdata="$dir/data" --mode=immediate --wait stop >&2 ||
                die "the server in $dir does not stop; not removing its directory"
        fi
    fi
    cd /
    rm -rf "$dir"
}

case $command in
start) start ;;
stop) stop ;;
*) usage ;;
esac
