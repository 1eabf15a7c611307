"""filter_node's parameters (one list for the plain and the managed node).

``PARAMS`` are the :class:`~cbf_filter.nodes.params.Param` declarations,
from which the node declares its parameters and ``docs/ros-interface.md``'s
table is generated; ``FILTER_KEYS`` are those passed on to
:class:`~cbf_filter.core.filter.safety_filter.FilterConfig`; ``LEVEL`` maps the
node's states to diagnostic levels.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from cbf_filter.core.distance.cloud_monitor import CloudSettings
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig
from cbf_filter.core.filter.safety_filter import FILTER_CHECKS, FilterConfig
from cbf_filter.core.filter.states import STATE_LEVELS
from cbf_filter.nodes.params import Param, StartupError, from_check
from cbf_filter.nodes.robot_config import limit_params, robot_params

_C, _CS = CloudConfig(), CloudSettings()
#: The cloud input (docs/perception.md); all read-only. cloud_topic empty: no cloud.
CLOUD_PARAMS = (
    Param('cloud_topic', '', 'sensor_msgs/PointCloud2 topic of a depth camera whose points are '
          'obstacles; empty = no cloud (the filter sees only the scene and markers)'),
    Param('cloud_frame', _CS.frame_id, 'frame_id the clouds must be stamped in (others are '
          'refused, with their frame)'),
    Param('camera_position', [0.0, 0.0, 0.0], 'Origin of cloud_frame in the scene frame '
          '(tf2_echo <scene frame> <cloud_frame>: Translation)', 'm', array=float),
    Param('camera_quaternion', [0.0, 0.0, 0.0, 1.0], 'Orientation (x, y, z, w) of cloud_frame '
          'in the scene frame (tf2_echo: Rotation in Quaternion); normalised, zero refused',
          array=float),
    Param('cloud_min_range', _C.min_range, 'Range crop in the sensor frame: points nearer are '
          'dropped', 'm', 0.0, 100.0),
    Param('cloud_max_range', _C.max_range, 'Range crop: points farther are dropped', 'm', 0.0,
          100.0, open_lo=True),
    Param('cloud_workspace_min', [float(v) for v in _C.workspace_min], 'Workspace box, lower '
          'corner (scene frame): points outside are dropped', 'm', array=float),
    Param('cloud_workspace_max', [float(v) for v in _C.workspace_max], 'Workspace box, upper '
          'corner', 'm', array=float),
    Param('voxel_size', _C.voxel, 'Voxel edge of the cloud filter', 'm', 0.001, 1.0),
    Param('min_points_per_voxel', _C.min_points_per_voxel, 'Voxels with fewer points are '
          'dropped (speckle)', '', 1, 100000),
    Param('max_voxels', _C.max_voxels, 'Refuse a cloud (with the count) that keeps more voxels '
          'than this, rather than slow down', '', 1, 10000000),
    Param('cloud_shadow_depth', _C.shadow_depth, 'The unseen space this deep behind every '
          'seen cell (away from the camera) counts as occupied: a camera sees only the faces '
          'turned to it; 0 = off', 'm', 0.0, 10.0),
    Param('self_filter_padding', _CS.padding, 'Self-filter: cloud points within this of the '
          'arm\'s (scaled) collision bodies are removed (MoveIt\'s padding)', 'm', 0.0, 1.0),
    Param('self_filter_scale', _CS.scale, 'Self-filter: the bodies are scaled by this first '
          '(MoveIt\'s scale)', '1', 1.0, 10.0),
    Param('cloud_timeout', _CS.cloud_timeout, 'Zero output when the newest accepted cloud is '
          'older than this (nav2 source_timeout); 0 = never stale', 's', 0.0, 100.0),
    Param('max_obstacle_speed', _CS.max_obstacle_speed, 'Speed cloud points may have (they '
          'carry none): the clearance to the cloud keeps speed x (age + horizon). The default '
          'is ISO/TS 15066\'s 1.6 m/s for people: lower it only for a cell where nothing the '
          'camera sees moves faster', 'm/s', 0.0, 10.0),
    Param('cloud_max_rate', _CS.max_update_rate, 'Clouds stamped closer than 1/rate after the '
          'last one handled are dropped unread; 0 = no limit', 'Hz', 0.0, 1000.0),
    Param('joint_tolerance', _CS.joint_tolerance, 'A cloud is refused when no joint state is '
          'this close to its stamp (the self-filter needs the arm where the camera saw it); '
          'unstamped joint states count at their arrival', 's', 0.0, 10.0),
    Param('cloud_best_effort', False, 'Subscribe cloud_topic best effort (for a camera '
          'publishing sensor-data QoS); default reliable, depth 1 (a best-effort reader loses '
          'a multi-megabyte cloud with any lost fragment)'),
    Param('cloud_max_bytes', 64_000_000, 'Refuse a cloud message larger than this unread '
          '(640x480 x 32-byte points is 9.8 MB)', 'B', 1, 2**31 - 1),
    Param('cloud_preprocess', 'process', 'Where clouds are received and preprocessed: process '
          '= a child process that subscribes to cloud_topic itself and sends back the kept '
          'voxels (the cloud never takes the filter\'s GIL); thread = a worker thread in the '
          'filter (docs/perception.md: measured)', choices=('process', 'thread')),
)


#: CloudConfig / CloudSettings field -> the parameter that sets it (for error lines).
_CLOUD_NAMES = {'min_range': 'cloud_min_range', 'max_range': 'cloud_max_range',
                'workspace_min': 'cloud_workspace_min', 'workspace_max': 'cloud_workspace_max',
                'voxel': 'voxel_size', 'max_update_rate': 'cloud_max_rate',
                'shadow_depth': 'cloud_shadow_depth'}


def cloud_settings(p) -> CloudSettings | None:
    """The :class:`CloudSettings` of the parameter values ``p`` (a node's, or a
    run_info's), None when ``cloud_topic`` is empty. Raises StartupError
    (one line naming the parameter)."""
    if not p.get('cloud_topic'):
        return None
    from cbf_filter.core.obstacles.scene import Pose, SceneError
    pos, quat = (np.asarray(p[k], dtype=float) for k in ('camera_position', 'camera_quaternion'))
    if pos.shape != (3,):
        raise StartupError(f"parameter 'camera_position' has {pos.size} values, expected 3")
    try:
        pose = Pose(pos, quat)
    except SceneError as exc:
        raise StartupError(f"parameter 'camera_quaternion': {exc}") from None
    try:
        config = CloudConfig(p['cloud_min_range'], p['cloud_max_range'],
                             p['cloud_workspace_min'], p['cloud_workspace_max'], p['voxel_size'],
                             p['min_points_per_voxel'], p['max_voxels'],
                             p['cloud_shadow_depth'])
        return CloudSettings(pose.rotation(), pose.position, p['cloud_frame'], config,
                             p['self_filter_padding'], p['self_filter_scale'],
                             p['cloud_timeout'], p['max_obstacle_speed'], p['cloud_max_rate'],
                             p['joint_tolerance'], clock_tolerance=p['clock_tolerance'])
    except ValueError as exc:
        text = str(exc).replace('cloud config ', '').replace('cloud settings ', '')
        for field_name, param in _CLOUD_NAMES.items():
            text = text.replace(f"'{field_name}'", f"'{param}'")
        raise StartupError(f'parameter {text}') from None


_D = FilterConfig()


def _filter(name: str, description: str, unit: str = '', **kw: Any) -> Param:
    """A parameter that sets the FilterConfig field ``name``: default
    (unless ``default=``) and range or choices from the core
    (``FILTER_CHECKS``); ``within``: the node's own narrower operating range."""
    default = kw.pop('default', getattr(_D, name))
    return from_check(name, default, description, unit, FILTER_CHECKS[name], **kw)


PARAMS = (
    *robot_params('Joint order of the commands; empty = the URDF\'s movable joints'),
    *limit_params(),
    Param('scene_file', '', 'Scene name (config/scenes/<name>.yaml) or YAML path; empty = no '
          'static obstacles'),
    _filter('method', 'Filter method', dynamic=True,
            stricter=('passthrough', 'linearized_sdf|sampled_cbf')),
    Param('allow_passthrough', False, 'Allow method passthrough (no filtering: benchmarks); '
          'diagnostics stay at WARN once it was used'),
    Param('allow_runtime_relaxation', False, 'Allow run-time parameter changes that loosen '
          'the filter (otherwise only stricter values are taken); diagnostics stay at WARN '
          'once one was taken'),
    _filter('rate_hz', 'Filter tick rate (dt = 1/rate_hz)', 'Hz', within=(1.0, 1000.0)),
    _filter('risk', 'Target violation probability; sets the sample count when samples = 0',
            '1', dynamic=True, stricter='lower'),
    # 'higher' compares the sample counts used: 0 stands for the count from risk.
    _filter('samples', 'Samples per tick; 0 = from risk (Lemma 3)', dynamic=True,
            stricter='higher'),
    _filter('beta', 'Confidence parameter of the scenario bound', '1'),
    _filter('kappa', 'CBF gain (class-K slope); kappa*dt is capped at 1', '1/s',
            within=(0.0, 1e6), dynamic=True, stricter='lower'),
    _filter('margin', 'Safe set is h >= margin', 'm', within=(0.0, 1.0)),
    _filter('velocity_scale', 'Fraction of the URDF velocity limits', '1', dynamic=True,
            stricter='lower'),
    _filter('latency_factor', 'Reachable ball uses dt * latency_factor', '1',
            within=(1.0, 100.0)),
    _filter('command_validity', 'T, the time a command is proven for (at least one '
          'period): ~/filtered_command expires at T; ~/filtered_trajectory travels u x T and '
          'is at rest at T + period/2; 0 = 1.5 periods', 's'),
    _filter('tick_budget', 'Fraction of the period a tick may compute; past it the tick '
          'answers on time with a command that needs no construction: the nominal scaled by '
          'the Lipschitz bound, or a certified linearised step (state deadline); '
          '0 = no deadline', '1', default=0.6),
    Param('command_out_type', 'trajectory', 'Command output: trajectory publishes '
          '~/filtered_trajectory (JointTrajectory, for joint_trajectory_controller) besides '
          '~/filtered_command; velocity publishes ~/filtered_command only (Float64MultiArray, '
          'for a forward command controller behind command_watchdog)',
          choices=('trajectory', 'velocity')),
    Param('thread_priority', 50, 'SCHED_FIFO priority of the node\'s thread when the system '
          'permits (one WARN line when not; ros2_control\'s controller manager default); 0 = '
          'off', '', 0, 99),
    Param('seed', _D.seed, 'Sampler seed', '', 0, 2**31 - 1),
    _filter('fallback', 'Command when the method fails: zero, or recover (one '
            'linearised-SDF step away, else zero)'),
    _filter('moving_fallback', 'The fallback when the scene has moving obstacles (a stopped '
            'arm can still be hit)'),
    _filter('recovery_gain', 'recover: the step away asks for d_dot >= gain x (margin - d) '
            'per close pair (soft when the box cannot)', '1/s', within=(0.0, 1e6)),
    _filter('moving_clearance_time', 'Moving obstacles: also keep the distance they travel '
            'in this time (at their speed bound)', 's', within=(0.0, 10.0)),
    _filter('verify_rounds', 'sampled_cbf: rebuilds with the failing point of the QP step '
            '(its end point, or a dip inside it) added as a sample'),
    _filter('verify_fraction', 'sampled_cbf: the end point is accepted when its clearance is '
            'at least this x margin', '1'),
    _filter('min_ball_scale', 'sampled_cbf: smallest scale of the input set and reachable '
            'ball, which follow the nominal speed (1 = the paper\'s fixed ball)', '1'),
    _filter('step_per_clearance', 'sampled_cbf: near obstacles a body moves at most this x '
            'clearance + 1 mm per tick; 0 = off', '1', within=(0.0, 100.0)),
    _filter('lag_fraction', 'With acceleration limits: the share of the clearance beyond the '
            'margin that a command\'s bend toward a new velocity may use; the rate box '
            '(a x dt per tick) narrows near obstacles so the arm turns more slowly there; 0 = '
            'always the whole box', '1'),
    _filter('min_rate_fraction', 'With acceleration limits: the narrowest rate box, as a '
            'fraction of a x dt', '1'),
    Param('reuse_barrier', _D.reuse_barrier, 'sampled_cbf: a constructed tick first tries the '
          'previous barrier with only d refitted to its samples and keeps it where it passes '
          'the nominal unchanged and the step verifies (support 1); false = build every time'),
    _filter('structure', 'Barrier Hessian structure'),
    _filter('barrier_form', 'QP barrier row: exact (SOCP) or conservative linear (OSQP)'),
    _filter('activation_distance', 'linearized_sdf: pairs closer than this get a row', 'm',
            within=(0.0, 10.0)),
    Param('command_timeout', 0.1, 'Zero output when the nominal command or joint state is '
          'older than this (arrival age on the node\'s ROS clock: sim time with '
          'use_sim_time)', 's', 0.0, 10.0, open_lo=True, dynamic=True, stricter='lower'),
    Param('max_state_age', 0.05, 'Zero output when the joint state is older than this by its '
          'header stamp (arrival age plus the delivery lag): the last command predicts the '
          'arm over about one period, not over many commands it may or may not have executed',
          's', 0.0, 10.0, open_lo=True),
    Param('clock_tolerance', _CS.clock_tolerance, 'How far a stamp (joint_states, cloud, '
          'nominal trajectory) may be ahead of this node\'s clock; farther is refused as '
          'stale with its offset (unsynchronised clocks: docs/safety.md#clocks). Behind, '
          'max_state_age, cloud_timeout and a trajectory\'s last point are the limits', 's',
          0.0, 10.0),
    Param('accept_foreign_clock', False, 'joint_states are stamped on another clock than '
          'this node\'s: their delay is measured against the smallest delay seen, not this '
          'clock, so a constant delay is invisible (the state prediction does not cover it); '
          'default: every stamp is judged on this clock. Replay a bag with use_sim_time '
          'instead'),
    Param('nominal_max_lead', 1.0, 'A nominal trajectory stamped ahead waits for its stamp '
          '(the previous nominal runs until then); one stamped farther ahead of this clock is '
          'refused', 's', 0.0, 100.0),
    Param('diagnostics_rate_hz', 5.0, 'Rate of /diagnostics (also sent on every state '
          'change)', 'Hz', 0.1, 100.0),
    Param('markers_rate_hz', 10.0, 'Rate of ~/markers; 0 = off', 'Hz', 0.0, 100.0),
    Param('max_nominal_factor', 10.0, 'Refuse (not clip) a nominal command whose magnitude '
          'on a joint exceeds this times its URDF velocity limit', '1', 1.0, 1e6),
    Param('max_jump', 0.2, 'Refuse a joint state moving a joint by more than this + 3 x '
          'velocity limit x elapsed since the last accepted one', 'rad', 0.0, 10.0),
    Param('max_obstacles', 256, 'Refuse an obstacles MarkerArray that would make more '
          'obstacles than this (scene_file + markers)', '', 1, 100000),
    *CLOUD_PARAMS,
)
FILTER_KEYS = ('method', 'rate_hz', 'risk', 'samples', 'beta', 'kappa', 'margin',
               'velocity_scale', 'latency_factor', 'seed', 'fallback', 'structure',
               'barrier_form', 'activation_distance', 'min_ball_scale', 'step_per_clearance',
               'moving_fallback', 'recovery_gain', 'moving_clearance_time', 'verify_rounds',
               'verify_fraction', 'tick_budget', 'lag_fraction',
               'min_rate_fraction', 'reuse_barrier')  # (+ command_validity: validity())
LEVEL = STATE_LEVELS  # (core/filter/states.py: the one table)
SPECS = {s.name: s for s in PARAMS}
RUNTIME = tuple(s.name for s in PARAMS if s.dynamic)


#: command_validity 0 means this many periods: the next command on time arrives
#: within the trajectory's hold (T − period/2 = one period).
VALIDITY_PERIODS = 1.5


def limit_config(limits, p) -> dict[str, Any]:
    """The FilterConfig fields of the robot's acceleration limits
    (:func:`~cbf_filter.nodes.robot_config.load_limits`) and ``controller_rate_hz``:
    no limits are the empty tuples (the instant-velocity model)."""
    out: dict[str, Any] = {'controller_rate_hz': p['controller_rate_hz']}
    if limits.limited:
        out['acceleration'] = tuple(float(a) for a in limits.acceleration)
    if limits.has_jerk:
        out['jerk'] = tuple(float(j) for j in limits.jerk)
    return out


NO_LIMITS_WARNING = ('no joint acceleration limits (joint_limits_file, acceleration_limits): '
                     'the guarantee assumes the arm changes its velocity at once')


def validity(p) -> float:
    """The command validity T (s) the parameters ``p`` ask for (0: 1.5 periods)."""
    return p['command_validity'] or VALIDITY_PERIODS / p['rate_hz']
