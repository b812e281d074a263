"""ABB ``egm.proto`` for RobotWare 6 (>= 6.07), generated into ``egm_pb2`` (private pool)."""
