#!/usr/bin/env bash
# Fails when a pure crate depends, directly or through another crate, on a runtime, a database,
# a web framework or protobuf: asterism-localize (the localization maths) and asterism-model
# (the map document and the shared types) must build without tokio, sqlx, axum, tonic, prost,
# hyper, reqwest or asterism-proto. Reads the normal dependency tree with every feature on
# (`cargo tree`, nothing is built); each of those names also stands for its family
# (tokio-util, prost-types, sqlx-core, ...).
set -euo pipefail
cd "$(dirname "$0")/.."

pure_crates=(asterism-localize asterism-model)
forbidden='^(tokio|sqlx|axum|tonic|prost|hyper|reqwest)(-[A-Za-z0-9_-]+)? v|^asterism-proto v'

failed=0
for crate in "${pure_crates[@]}"; do
  if ! tree=$(cargo tree --locked -p "$crate" --all-features -e normal --prefix none); then
    echo "check-pure-crates: cargo tree failed for $crate" >&2
    failed=1
    continue
  fi
  found=$(printf '%s\n' "$tree" | grep -E "$forbidden" | sed 's/ (.*//' | sort -u || true)
  if [ -n "$found" ]; then
    echo "check-pure-crates: $crate must stay pure but depends on:" >&2
    printf '%s\n' "$found" | sed 's/^/  /' >&2
    echo "  (cargo tree -p $crate -e normal -i NAME shows the path)" >&2
    failed=1
  else
    echo "check-pure-crates: $crate: no runtime, database, web or protobuf crate"
  fi
done
exit "$failed"
