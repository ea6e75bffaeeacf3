"""Topic names of the bacal graph: the contract (docs/interface.md) and the project's own.

Plain strings, so the pure tools (replay, info) and the nodes (through ``bacal_ros``) name every
topic from this one table.
"""

ANGLE = '/bacal/turntable/angle'
TARGET = '/bacal/turntable/target'
SPECIFIC_FORCE = '/bacal/accel/specific_force'
ACCEL_RAW = '/bacal/accel/raw'
FACE = '/bacal/run/face'
FACE_REQUEST = '/bacal/run/face_request'
NEXT_ANGLE = '/bacal/run/next_angle'
STATUS = '/bacal/run/status'
RESULT = '/bacal/estimator/result'
DWELLS = '/bacal/estimator/dwells'
RUN_INPUTS = '/bacal/estimator/run_inputs'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

#: The namespace every project topic lives under (what the recorder records, with DIAGNOSTICS).
NAMESPACE = '/bacal/'
