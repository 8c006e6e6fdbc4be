#!/usr/bin/env bash
# A throwaway local PostgreSQL server for the distributed-tuning tests (and for trying a cluster set-up on one machine).
#
#   scripts/start_postgres.sh install        install Debian's `postgresql` with apt-get if no server binary is found
#   scripts/start_postgres.sh start [PORT]   start a fresh server on 127.0.0.1:PORT (default: a free port) and print
#                                            PGDATA=<data folder> and DATABASE_URL=<SQLAlchemy URL of database optuna>
#   scripts/start_postgres.sh stop PGDATA    stop that server and delete its folder
#
# The server runs as the invoking user, or as the `postgres` system user when invoked as root (PostgreSQL refuses to
# run as root). It trusts local connections and listens on the loopback address only. Exit code 3: no server binary.
set -euo pipefail

find_bindir() {
    # the server tools' own folder (pg_ctl may be a link elsewhere on PATH; Debian keeps them off PATH)
    local dir candidates=()
    if command -v pg_ctl >/dev/null 2>&1; then
        candidates+=("$(dirname "$(readlink -f "$(command -v pg_ctl)")")")
    fi
    candidates+=($(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r || true))
    for dir in "${candidates[@]}"; do
        if [[ -x "$dir/pg_ctl" && -x "$dir/initdb" && -x "$dir/createdb" ]]; then
            echo "$dir"
            return
        fi
    done
}

as_server_user() {
    if [[ $EUID -eq 0 ]]; then
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

command=${1:-}
case "$command" in
install)
    if [[ -n "$(find_bindir)" ]]; then
        echo "PostgreSQL server found in $(find_bindir)"
        exit 0
    fi
    if [[ $EUID -ne 0 ]] || ! command -v apt-get >/dev/null 2>&1; then
        echo "no PostgreSQL server found, and apt-get cannot be used here (needs root on Debian/Ubuntu)" >&2
        exit 3
    fi
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends postgresql >/dev/null
    echo "PostgreSQL server installed in $(find_bindir)"
    ;;
start)
    bindir=$(find_bindir)
    if [[ -z "$bindir" ]]; then
        echo "no PostgreSQL server binary (pg_ctl, initdb) found: run '$0 install'" >&2
        exit 3
    fi
    port=${2:-$(free_port)}
    # not under the caller's temp folder, which the postgres user may not be able to enter
    root=$(mktemp -d /tmp/sb3-dex-postgres.XXXXXX)
    mkdir -p "$root/data" "$root/socket"
    if [[ $EUID -eq 0 ]]; then
        chown -R postgres: "$root"
    fi
    as_server_user "$bindir/initdb" -D "$root/data" -U postgres -A trust -E UTF8 >"$root/initdb.log" 2>&1 \
        || { cat "$root/initdb.log" >&2; exit 1; }
    as_server_user "$bindir/pg_ctl" -D "$root/data" -l "$root/server.log" -w -t 60 \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $root/socket" start >/dev/null \
        || { cat "$root/server.log" >&2; exit 1; }
    if ! as_server_user "$bindir/createdb" -h 127.0.0.1 -p "$port" -U postgres optuna; then
        as_server_user "$bindir/pg_ctl" -D "$root/data" -m fast -w stop >/dev/null || true
        rm -rf "$root"
        exit 1
    fi
    echo "PGDATA=$root/data"
    echo "DATABASE_URL=postgresql+psycopg2://postgres@127.0.0.1:$port/optuna"
    ;;
stop)
    data=${2:?usage: $0 stop PGDATA}
    root=$(dirname "$data")
    if [[ "$root" != /tmp/sb3-dex-postgres.* ]]; then
        echo "$data is not a data folder made by '$0 start'" >&2
        exit 2
    fi
    bindir=$(find_bindir)
    as_server_user "$bindir/pg_ctl" -D "$data" -m fast -w stop >/dev/null
    rm -rf "$root"
    ;;
*)
    echo "usage: $0 install | start [PORT] | stop PGDATA" >&2
    exit 2
    ;;
esac
