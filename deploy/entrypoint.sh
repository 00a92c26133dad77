#!/bin/sh
# Container entrypoint of mapalign-server. Arguments go to the server unchanged. Two optional
# inputs come from the environment (Kubernetes sets them; compose and `docker run` need neither):
#   MAPALIGN_MAPS_FILE   lines `ID=PATH` (or `ORDINAL ID=PATH`): one --map flag each; with an
#                        ORDINAL column only the lines of this pod's ordinal (the number at the end
#                        of its hostname, as a StatefulSet names pods) are used
#   MAPALIGN_FUSION_FILE lines `MAP_ID ORDINAL`: --fusion-maps gets the map ids owned by this
#                        ordinal ("none" when it owns none): exactly one fused-map writer per map
# Blank lines and lines starting with '#' are ignored.
set -eu
ordinal="${MAPALIGN_ORDINAL:-}"
if [ -z "$ordinal" ]; then
  host="$(hostname)"
  case "$host" in
    *-[0-9]*) ordinal="${host##*-}" ;;
    *) ordinal="0" ;;
  esac
fi
case "$ordinal" in
  ''|*[!0-9]*) echo "mapalign-entrypoint: bad ordinal '$ordinal'" >&2; exit 2 ;;
esac

if [ -n "${MAPALIGN_MAPS_FILE:-}" ]; then
  [ -r "$MAPALIGN_MAPS_FILE" ] || { echo "mapalign-entrypoint: cannot read $MAPALIGN_MAPS_FILE" >&2; exit 2; }
  while read -r a b rest || [ -n "${a:-}" ]; do  # also a last line without newline
    case "$a" in ''|'#'*) continue ;; esac
    if [ -n "$b" ]; then            # ORDINAL ID=PATH
      [ "$a" = "$ordinal" ] && set -- "$@" --map "$b"
    else                             # ID=PATH
      set -- "$@" --map "$a"
    fi
  done < "$MAPALIGN_MAPS_FILE"
fi
if [ -n "${MAPALIGN_FUSION_FILE:-}" ]; then
  [ -r "$MAPALIGN_FUSION_FILE" ] || { echo "mapalign-entrypoint: cannot read $MAPALIGN_FUSION_FILE" >&2; exit 2; }
  owned=""
  while read -r id owner rest || [ -n "${id:-}" ]; do
    case "$id" in ''|'#'*) continue ;; esac
    [ "$owner" = "$ordinal" ] && owned="${owned:+$owned,}$id"
  done < "$MAPALIGN_FUSION_FILE"
  set -- "$@" --fusion-maps "${owned:-none}"
fi
echo "mapalign-entrypoint: ordinal $ordinal: mapalign-server $*" >&2
exec mapalign-server "$@"
