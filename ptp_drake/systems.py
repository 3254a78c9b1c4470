"""Drake LeafSystems of the servo loop, each templated on float and AutoDiffXd.

Port conventions:
    ``X_WC``: camera pose as 12 numbers, R_WC column-major then p_WC.
    ``X_WS``: surface pose, the same 12 numbers (surfaces.Surface).
    ``plane_W``: (n_W, d_W) of a planar surface n_W . p + d_W = 0 in the world.
    ``p_CS``: the N spots of the N lasers in the camera frame, N x 3 row-major (N = 4: the paper's cross).
    ``pixels``: (u1, v1, ..., uN, vN).
    ``x``: estimated normalized points (x1, y1, ..., xN, yN).
    ``V_C``: camera twist (V, Omega) in the camera frame (eq. 1).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import RollPitchYaw_, RotationMatrix_
from pydrake.systems.framework import BasicVector_, LeafSystem_, SystemBase
from pydrake.systems.scalar_conversion import TemplateSystem

from .camera import check_in_image, normalize, pose_to_vector, project, vector_to_pose  # noqa: F401 (re-exported)
from .config import Intrinsics
from .control import ServoLaw
from .errors import ServoTermination
from .features import FeatureContext, FeatureSet
from .geometry import laser_rays_C
from .scalar import scalar_value
from .se3 import se3_exp_body
from .surfaces import Pose, Surface, make_surface

#: Scalar types every system converts to (symbolic Expression is not supported).
SCALARS = [float, AutoDiffXd]


@TemplateSystem.define("SurfaceSystem_", T_list=SCALARS)
def SurfaceSystem_(T):
    class Impl(LeafSystem_[T]):
        """The object surface (surfaces.Surface) at its pose X_WS(t); outputs ``X_WS`` (12) and, planar, ``plane_W`` (4).

        A still surface depends on nothing: its outputs are computed once (the goal of the linearization is an
        equilibrium); a moving one (a nonzero twist) depends on time.
        """

        def _construct(self, surface: Surface | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.surface = make_surface() if surface is None else surface
            ticket = SystemBase.time_ticket() if self.surface.moving else SystemBase.nothing_ticket()
            X0 = self.surface.pose(0.0)
            self._X_WS0 = X0.to_vector()
            self.DeclareVectorOutputPort("X_WS", 12, self._calc_pose, prerequisites_of_calc={ticket})
            if self.surface.is_planar:
                self._plane_W0 = np.concatenate([*map(np.atleast_1d, self.surface.plane(X0))])
                self.DeclareVectorOutputPort("plane_W", 4, self._calc_plane, prerequisites_of_calc={ticket})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.surface, converter=converter)

        def _calc_pose(self, context, output):
            if not self.surface.moving:
                output.SetFromVector(self._X_WS0)
                return
            output.SetFromVector(self.surface.pose(context.get_time()).to_vector())

        def _calc_plane(self, context, output):
            if not self.surface.moving:
                output.SetFromVector(self._plane_W0)
                return
            n_W, d_W = self.surface.plane(self.surface.pose(context.get_time()))
            output.SetFromVector(np.concatenate([n_W, [d_W]]))

    return Impl


@TemplateSystem.define("FreeCameraPlant_", T_list=SCALARS)
def FreeCameraPlant_(T):
    class Impl(LeafSystem_[T]):
        """Free-flying camera: q = (p_WC, rpy_WC), qdot from the twist V_C in the camera frame (eq. 1).

        Input ``V_C`` (6); outputs ``X_WC`` (12, depends on the state only) and ``q`` (6).
        """

        def _construct(self, q0=np.zeros(6), converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.q0 = np.asarray(q0, float)
            self.DeclareContinuousState(BasicVector_[T](self.q0))
            self._RPY, self._Rot = RollPitchYaw_[T], RotationMatrix_[T]  # template lookups are slow
            self._V_C = self.DeclareVectorInputPort("V_C", 6)
            self.DeclareVectorOutputPort("X_WC", 12, self._calc_pose, prerequisites_of_calc={SystemBase.xc_ticket()})
            self.DeclareVectorOutputPort("q", 6, self._calc_q, prerequisites_of_calc={SystemBase.xc_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.q0, converter=converter)

        def DoCalcTimeDerivatives(self, context, derivatives):
            """X_WC' = X_WC [V, Omega]^ for the commanded body twist."""
            q = context.get_continuous_state_vector().CopyToVector()
            v = self._V_C.Eval(context)
            rpy = self._RPY(q[3:])
            R_WC = self._Rot(rpy).matrix()
            pdot = R_WC @ v[:3]
            rpydot = rpy.CalcRpyDtFromAngularVelocityInChild(v[3:])
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([pdot, rpydot]))

        def _calc_q(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

        def _calc_pose(self, context, output):
            q = context.get_continuous_state_vector().CopyToVector()
            R_WC = self._Rot(self._RPY(q[3:])).matrix()
            output.SetFromVector(pose_to_vector(R_WC, q[:3]))

    return Impl


@TemplateSystem.define("DiscreteFreeCameraPlant_", T_list=SCALARS)
def DiscreteFreeCameraPlant_(T):
    class Impl(LeafSystem_[T]):
        """Free-flying camera sampled at ``period``: the exact zero-order-hold motion of eq. 1.

        Discrete state: the 12-vector X_WC (R_WC column-major, p_WC), updated every
        period (first update at t = 0) by the SE(3) exponential of the held body twist
        (se3.se3_exp_body): X_WC(k+1) = X_WC(k) exp(period [V, Omega]^).
        Input ``V_C`` (6); outputs ``X_WC`` (12, the state) and ``q`` (6: p_WC, rpy_WC),
        the ports of FreeCameraPlant.
        """

        def _construct(self, X_WC0=None, period=0.04, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.X_WC0 = np.asarray(pose_to_vector(np.eye(3), np.zeros(3)) if X_WC0 is None else X_WC0, float)
            self.period = float(period)
            if not self.period > 0:
                from .errors import ConfigError

                raise ConfigError(f"period: the discrete camera needs a period > 0 s, got {period}")
            self._RPY, self._Rot = RollPitchYaw_[T], RotationMatrix_[T]
            state = self.DeclareDiscreteState(BasicVector_[T](self.X_WC0))
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._V_C = self.DeclareVectorInputPort("V_C", 6)
            self.DeclareStateOutputPort("X_WC", state)
            self.DeclareVectorOutputPort("q", 6, self._calc_q, prerequisites_of_calc={SystemBase.xd_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.X_WC0, other.period, converter=converter)

        def _update(self, context, discrete_state):
            R_WC, p_WC = vector_to_pose(context.get_discrete_state_vector().CopyToVector())
            v = self._V_C.Eval(context)
            R_next, p_next = se3_exp_body(R_WC, p_WC, v[:3], v[3:], self.period)
            discrete_state.set_value(0, pose_to_vector(R_next, p_next))

        def _calc_q(self, context, output):
            R_WC, p_WC = vector_to_pose(context.get_discrete_state_vector().CopyToVector())
            rpy = self._RPY(self._Rot(R_WC)).vector()
            output.SetFromVector(np.concatenate([p_WC, rpy]))

    return Impl


@TemplateSystem.define("LaserCrossSystem_", T_list=SCALARS)
def LaserCrossSystem_(T):
    class Impl(LeafSystem_[T]):
        """The lasers (the paper's four on a cross, or a ``layout`` of N: (p_LO, u_L), geometry.laser_rays_C) at pose
        X_CL; the spots are where they meet the surface (Surface.intersect).

        Inputs ``X_WC`` (12), ``X_WS`` (12, the surface pose: SurfaceSystem); output ``p_CS`` (3N).
        """

        def _construct(
            self,
            L=0.15,
            R_CL=np.eye(3),
            p_CL=np.zeros(3),
            direction_errors=None,
            surface=None,
            layout=None,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.args = (L, np.asarray(R_CL, float), np.asarray(p_CL, float), direction_errors)
            self.layout = layout
            self.surface = make_surface() if surface is None else surface
            self.p_CO, self.u_C = laser_rays_C(*self.args, layout=layout)
            self._n = 3 * len(self.p_CO)
            self._X_WC = self.DeclareVectorInputPort("X_WC", 12)  # port handles: get_input_port(i) costs ~1 us
            self._X_WS = self.DeclareVectorInputPort("X_WS", 12)
            self.DeclareVectorOutputPort("p_CS", self._n, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other.args, surface=other.surface, layout=other.layout, converter=converter)

        def _calc(self, context, output):
            X_WC = Pose.from_vector(self._X_WC.Eval(context))
            X_WS = Pose.from_vector(self._X_WS.Eval(context))
            if self.surface.moving and self.surface.is_planar:
                self._check_sensor_side(X_WS, X_WC, context.get_time())
            output.SetFromVector(self.surface.intersect(X_WS, X_WC, self.p_CO, self.u_C).reshape(self._n))

        def _check_sensor_side(self, X_WS, X_WC, t) -> None:
            """ServoTermination('surface_reached_camera') when the camera centre or a laser origin is on the far side
            of a moving plane (n_C . p + d_C >= 0; the camera side is < 0)."""
            n_C, d_C = self.surface.plane(X_WS, X_WC)
            points = np.vstack([np.zeros((1, 3)), self.p_CO])
            side = np.array([scalar_value(v) for v in points @ n_C + d_C])
            if np.any(side >= 0.0):
                raise ServoTermination(
                    "surface_reached_camera",
                    f"the moving surface reached the camera and laser cross at t = {scalar_value(t):.4g} s "
                    f"(largest signed distance {side.max():.3g} m; the loop did not move away fast enough)",
                )

    return Impl


@TemplateSystem.define("CameraProjection_", T_list=SCALARS)
def CameraProjection_(T):
    class Impl(LeafSystem_[T]):
        """Pinhole projection to pixels with optional additive noise.

        Inputs ``p_CS`` (3N) and ``pixel_noise`` (2N, optional, multiplied by
        ``noise_std``); output ``pixels`` (2N), N = ``n_lasers``. With ``image_bounds`` a spot
        outside the image raises ServoTermination('spot_left_image').
        """

        def _construct(self, intrinsics=Intrinsics(), noise_std=0.0, image_bounds=True, n_lasers=4, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.intrinsics, self.noise_std, self.image_bounds = intrinsics, float(noise_std), image_bounds
            self.n_lasers = n = int(n_lasers)
            self._p_CS = self.DeclareVectorInputPort("p_CS", 3 * n)
            self._noise = self.DeclareVectorInputPort("pixel_noise", 2 * n)
            self.DeclareVectorOutputPort("pixels", 2 * n, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other.intrinsics, other.noise_std, other.image_bounds, other.n_lasers, converter=converter
            )

        def _calc(self, context, output):
            p_CS = self._p_CS.Eval(context).reshape(self.n_lasers, 3)
            pixels = project(self.intrinsics, p_CS).reshape(2 * self.n_lasers)
            noise_port = self._noise
            if self.noise_std > 0 and noise_port.HasValue(context):
                pixels = pixels + self.noise_std * noise_port.Eval(context)
            if self.image_bounds:
                check_in_image(self.intrinsics, pixels)
            output.SetFromVector(pixels)

    return Impl


@TemplateSystem.define("FeatureExtractor_", T_list=SCALARS)
def FeatureExtractor_(T):
    class Impl(LeafSystem_[T]):
        """Pixels -> normalized points (estimated intrinsics) -> features.

        Input ``pixels`` (2N); outputs ``x`` (2N), ``s`` (k) and ``e`` = s - s* (k), N the lasers of x* (``ctx``),
        k the size of s*.
        """

        def _construct(
            self,
            features: FeatureSet = None,
            ctx: FeatureContext = None,
            intrinsics: Intrinsics = Intrinsics(),
            s_star=None,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.features, self.ctx, self.intrinsics = features, ctx, intrinsics
            self.s_star = np.asarray(s_star, float)
            assert features is not None, "features: a FeatureSet is required"
            k = len(self.s_star)
            assert ctx is not None, "ctx: a FeatureContext is required"
            self._n = n = 2 * len(np.reshape(ctx.x_star, (-1, 2)))
            self._pixels = self.DeclareVectorInputPort("pixels", n)
            self._x = self.DeclareVectorOutputPort("x", n, self._calc_x)
            self._s = self.DeclareVectorOutputPort("s", k, self._calc_s)
            self.DeclareVectorOutputPort("e", k, self._calc_e)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.features, other.ctx, other.intrinsics, other.s_star, converter=converter)

        def _calc_x(self, context, output):
            output.SetFromVector(normalize(self.intrinsics, self._pixels.Eval(context).reshape(-1, 2)).reshape(self._n))

        def _calc_s(self, context, output):
            x = self._x.Eval(context).reshape(-1, 2)
            output.SetFromVector(self.features.value(x, self.ctx))

        def _calc_e(self, context, output):
            output.SetFromVector(self._s.Eval(context) - self.s_star)

    return Impl


@TemplateSystem.define("ServoController_", T_list=SCALARS)
def ServoController_(T):
    class Impl(LeafSystem_[T]):
        """v = -lambda (C L^)^+ C (s - s*) (eq. 33), sampled with zero-order hold or continuous.

        Inputs ``x`` (2N), ``s`` (k), ``e`` (k) and, with a law's feedforward, ``r_hat`` (k, feedforward.py: the
        estimated de/dt, v = -K* (lambda e + r_hat)); output ``V_C`` (6). With
        ``period > 0`` the twist is a discrete state updated every period
        (first update at t = 0); with ``period == 0`` it is direct feedthrough.
        """

        def _construct(self, law: ServoLaw = None, period=0.04, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.law, self.period = law, float(period)
            assert law is not None, "law: a ServoLaw is required"
            k = law.L_star.shape[0]
            self._x = self.DeclareVectorInputPort("x", 2 * len(np.reshape(law.ctx.x_star, (-1, 2))))
            self._s = self.DeclareVectorInputPort("s", k)
            self._e = self.DeclareVectorInputPort("e", k)
            self._r_hat = self.DeclareVectorInputPort("r_hat", k) if law.feedforward != "none" else None
            if self.period > 0:
                state = self.DeclareDiscreteState(6)
                self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
                self.DeclareStateOutputPort("V_C", state)
            else:
                self.DeclareVectorOutputPort("V_C", 6, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.law, other.period, converter=converter)

        def _twist(self, context):
            e = self._e.Eval(context)
            if self.law.law == "constant":  # v = -lambda K* e: x and s are not needed
                r_hat = self._r_hat.Eval(context) if self._r_hat is not None else None
                return self.law.twist(None, None, e, r_hat)
            return self.law.twist(self._x.Eval(context).reshape(-1, 2), self._s.Eval(context), e)

        def _update(self, context, discrete_state):
            discrete_state.set_value(0, self._twist(context))

        def _calc(self, context, output):
            output.SetFromVector(self._twist(context))

    return Impl


SurfaceSystem = SurfaceSystem_[None]
FreeCameraPlant = FreeCameraPlant_[None]
DiscreteFreeCameraPlant = DiscreteFreeCameraPlant_[None]
LaserCrossSystem = LaserCrossSystem_[None]
CameraProjection = CameraProjection_[None]
FeatureExtractor = FeatureExtractor_[None]
ServoController = ServoController_[None]
