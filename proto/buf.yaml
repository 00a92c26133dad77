# buf (https://buf.build, npm @bufbuild/buf) configuration of the wire contract; this directory
# is the module root. `buf lint` here is CTest buf_lint_test (scripts/test.sh installs buf).
version: v1
lint:
  use:
    - STANDARD
  ignore:
    # Copies of other projects' files, kept exactly as upstream defines them (their names are
    # their wire contract, not ours): grpc.health.v1 and googleapis' google.rpc messages.
    - grpc/health/v1/health.proto
    - google/rpc
  ignore_only:
    # Hypothesis.T_map_submap and LocalizeRequest.Scan.T_odom_scan keep the pose convention of the
    # whole project (T_a_b maps b into a). A rename keeps the binary wire but changes the JSON
    # name (TMapSubmap -> tMapSubmap) and the Python attribute clients use.
    FIELD_LOWER_SNAKE_CASE:
      - mapalign/v1/mapalign.proto
    # TraversabilityClass values (TRAVERSABILITY_UNKNOWN = 0, ...): renaming them changes the JSON
    # wire form (enum values travel as names) and the generated constants clients use.
    ENUM_VALUE_PREFIX:
      - mapalign/v1/mapalign.proto
    ENUM_ZERO_VALUE_SUFFIX:
      - mapalign/v1/mapalign.proto
    # LoadMap, UploadMap and GetMapInfo answer MapInfo, WatchOctoMap streams OctoMapUpdate: new
    # wrapper response messages would change the wire of four published RPCs.
    RPC_REQUEST_RESPONSE_UNIQUE:
      - mapalign/v1/mapalign.proto
    RPC_RESPONSE_STANDARD_NAME:
      - mapalign/v1/mapalign.proto
breaking:
  use:
    - WIRE_JSON
