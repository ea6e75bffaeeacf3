"""Topic names of the bacal graph: the contract (docs/interface.md) and the project's own.

Plain strings, so the pure tools (replay, info) and the nodes (through ``bacal_ros``) name every
topic from this one table.
"""

ANGLE = '/bacal/turntable/angle'
TARGET = '/bacal/turntable/target'
SPECIFIC_FORCE = '/bacal/accel/specific_force'
ACCEL_RAW = '/bacal/accel/raw'
FACE = '/bacal/run/face'
#: The node that owns FACE (bacal_bringup's ``face``): its integer parameter ``face`` sets it.
FACE_OWNER = '/bacal_face'
FACE_REQUEST = '/bacal/run/face_request'
NEXT_ANGLE = '/bacal/run/next_angle'
STATUS = '/bacal/run/status'
#: Plottable monitoring (``sensor_msgs/JointState`` of ``bacal_core.run.monitoring`` series).
PROGRESS = '/bacal/run/progress'
DWELL_STATS = '/bacal/estimator/dwell_stats'
FIT = '/bacal/estimator/fit'
ESTIMATE_PARAMETERS = '/bacal/estimator/parameters'
RESIDUALS_X = '/bacal/estimator/residuals/x'
RESIDUALS_Y = '/bacal/estimator/residuals/y'
RESIDUALS_Z = '/bacal/estimator/residuals/z'
#: The stand in 3D (``visualization_msgs/MarkerArray`` in the frame ``stand``).
STAND_VIEW = '/bacal/view/stand'
RESULT = '/bacal/estimator/result'
DWELLS = '/bacal/estimator/dwells'
RUN_INPUTS = '/bacal/estimator/run_inputs'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

#: The namespace every project topic lives under (what the recorder records, with DIAGNOSTICS).
NAMESPACE = '/bacal/'
