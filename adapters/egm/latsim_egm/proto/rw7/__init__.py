"""ABB ``egm.proto`` for RobotWare 7, generated into ``egm_pb2`` (private pool)."""
