#!/bin/sh
# Container entry point. `agent [ARGS]` (the default) runs one swarm-agent --id K; anything else
# runs as given (swarm-router ..., swarm-world ..., swarm dashboard ...).
#
# K is $SWARM_AGENT_ID when set (one container per robot computer: set it there). Otherwise
# (`docker compose up --scale agent=N` on one machine) each agent container claims the lowest
# free id by an atomic mkdir in the shared volume /ids/<run>/, and keeps it across its own
# restarts. `docker compose down -v` clears the claims.
set -eu
if [ "${1:-agent}" = "agent" ]; then
  [ $# -gt 0 ] && shift
  run="${SWARM_RUN:-default}"
  id="${SWARM_AGENT_ID:-}"
  if [ -z "$id" ] && [ -f "$HOME/.swarm-id" ]; then
    id="$(cat "$HOME/.swarm-id")"
  fi
  if [ -z "$id" ]; then
    mkdir -p "/ids/$run"
    k=0
    until mkdir "/ids/$run/$k" 2>/dev/null; do
      k=$((k + 1))
      [ "$k" -lt 100000 ] || { echo "entrypoint: no free agent id in /ids/$run" >&2; exit 2; }
    done
    id=$k
    echo "$id" > "$HOME/.swarm-id"
  fi
  echo "entrypoint: swarm-agent --id $id (run $run)" >&2
  set -- --id "$id" --run "$run" --connect "${SWARM_CONNECT:-tcp/127.0.0.1:7447}" \
    --config "${SWARM_AGENT_CONFIG:-/config/agent.toml}" "$@"
  if [ -n "${SWARM_TLS:-}" ]; then
    set -- "$@" --tls "$SWARM_TLS"
  fi
  exec swarm-agent "$@"
fi
exec "$@"
