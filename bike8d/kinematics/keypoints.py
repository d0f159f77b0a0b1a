"""The 11 bicycle keypoints (SPEC §3): order, names, skeleton and mirror pairs.

Body frame (SPEC §1), seen from the bicycle's right (drive) side, as the camera sees it
at the identity pose::

                 0,1 handles
                   \\ 3 steering_axis_1 (top of head tube)
        8 seat      \\
          \\         4 steering_axis_2 (fork crown)
           \\          \\
    10 rear  \\   7      2 front_wheel_center
     wheel    \\ /   \\
              5,6 pedals (cranks horizontal at theta_p = 0, right pedal forward)
    ------------9 ground------------------>  x forward
                |
                v  y down         z = the bicycle's left (out of the page, away from camera)

Everything else imports these names; no bare indices outside this file.
"""

NAMES: tuple[str, ...] = (
    "left_handle",
    "right_handle",
    "front_wheel_center",
    "steering_axis_1",
    "steering_axis_2",
    "pedal_right",
    "pedal_left",
    "pedal_axle",
    "seat",
    "ground",
    "rear_wheel_center",
)
NUM_KEYPOINTS = len(NAMES)

LEFT_HANDLE = 0
RIGHT_HANDLE = 1
FRONT_WHEEL_CENTER = 2
STEERING_AXIS_1 = 3  # upper point of the head-tube axis, at the stem
STEERING_AXIS_2 = 4  # lower point, at the fork crown
PEDAL_RIGHT = 5
PEDAL_LEFT = 6
PEDAL_AXLE = 7
SEAT = 8
GROUND = 9
REAR_WHEEL_CENTER = 10

# Keypoints moved by each articulation (SPEC §3); the rest never move in the body frame.
STEERED = (LEFT_HANDLE, RIGHT_HANDLE, FRONT_WHEEL_CENTER)
PEDALLED = (PEDAL_RIGHT, PEDAL_LEFT)
FIXED = (STEERING_AXIS_1, STEERING_AXIS_2, PEDAL_AXLE, SEAT, GROUND, REAR_WHEEL_CENTER)

# Horizontal image flip mirrors the bicycle: left/right keypoints swap (SPEC §3).
FLIP_PAIRS = ((LEFT_HANDLE, RIGHT_HANDLE), (PEDAL_RIGHT, PEDAL_LEFT))
FLIP_PERMUTATION: tuple[int, ...] = tuple(
    {a: b for p in FLIP_PAIRS for a, b in (p, p[::-1])}.get(i, i) for i in range(NUM_KEYPOINTS)
)

# Skeleton edges (0-based) for drawing; COCO files store them 1-based.
SKELETON: tuple[tuple[int, int], ...] = (
    (LEFT_HANDLE, STEERING_AXIS_1),
    (RIGHT_HANDLE, STEERING_AXIS_1),
    (STEERING_AXIS_1, STEERING_AXIS_2),
    (STEERING_AXIS_2, FRONT_WHEEL_CENTER),
    (STEERING_AXIS_1, SEAT),
    (STEERING_AXIS_2, PEDAL_AXLE),
    (SEAT, PEDAL_AXLE),
    (SEAT, REAR_WHEEL_CENTER),
    (PEDAL_AXLE, REAR_WHEEL_CENTER),
    (PEDAL_AXLE, PEDAL_RIGHT),
    (PEDAL_AXLE, PEDAL_LEFT),
    (PEDAL_AXLE, GROUND),
)

# SPEC §5 visibility flags.
VIS_OUTSIDE = 0  # outside the image / not labelled (stored as 0, 0, 0)
VIS_OCCLUDED = 1  # inside the image, hidden
VIS_VISIBLE = 2
