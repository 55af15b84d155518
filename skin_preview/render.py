"""Offscreen pictures of a deformed shell: MuJoCo frames of a rig's shell and skeleton, over a show.

Data form
---------
Images are ``(H, W, 3)`` uint8 RGB arrays, row 0 at the top. A frame is rendered from the shell's
deformed ``vertices (V, 3)`` float64 (world, metres; from :func:`skin_preview.shell.deform`) and, for
the skeleton, the posed bone matrices ``world (B, 4, 4)`` of :meth:`kinematics.Rig.forward`.

The scene (an ``MjSpec`` compiled once per :class:`ShellRenderer`, rendered offscreen with MuJoCo's
``mjv_updateScene`` / ``mjr_render`` / ``mjr_readPixels`` as ``mujoco.Renderer`` does it):

- the shell as a MuJoCo *skin* (a render-only triangle mesh) bound to the world body with unit
  weights. ``mjv_updateScene`` fills ``scene.skinvert`` / ``scene.skinnormal`` from it, and
  ``mjr_render`` uploads those two arrays to the GPU on every call; :meth:`ShellRenderer.render`
  overwrites them between the two with our own deformed vertices and their face normals, so no
  model field is mutated and no private renderer state is touched. (MuJoCo's own LBS of the skin
  runs on the single world bone, i.e. is the identity.)
- with ``skeleton``: one mocap body per bone carrying a thin capsule from its origin to its tip
  (a sphere for a zero-length bone) and a ball at each jointed bone's origin; the shell is then
  translucent (``SKELETON_SHELL_ALPHA``) so the bones show through;
- the studio of :mod:`skin_preview.studio`: a floor under the show's lowest point, a key, a fill and
  a rim light, a gradient backdrop (MuJoCo's skybox), and the key's soft shadow, a floor texture that
  :meth:`ShellRenderer.render` redraws from the deformed vertices (:mod:`skin_preview.shadow`) and
  uploads (``mjr_uploadTexture``) before each frame;
- one camera for the whole run (:mod:`skin_preview.camera`): a preset view (three-quarter front,
  slightly above, by default) framing ``frame``, the show's deformed shell, at ~70 % of the height.

The skin is shaded smoothly: its per-vertex normals (:func:`vertex_normals`, area weighted) are
computed from each deformed frame. ``RenderOptions.fast`` (the default) turns multisampling and
reflections off and draws the skeleton with fewer facets; ``shadows=False`` drops the shadow.

Labels, side-by-side panels, contact sheets and the image / video files are
:mod:`skin_preview.images`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from kinematics import Rig
from kinematics.rotation_matrix import quat_from_matrix_impl

from skin_preview.camera import View, framing_points, look_at_points
from skin_preview.images import side_by_side
from skin_preview.shell import ShellMesh, pose
from skin_preview.strain_paint import STRAIN_RGB, StrainPaint
from skin_preview.studio import SHELL_RGB, add_studio
from skin_preview.weights import bone_distances

__all__ = [
    "METHOD_TITLES", "SHELL_RGB", "SKELETON_SHELL_ALPHA", "RenderOptions", "ShellRenderer", "View", "framing_points",
    "import_mujoco", "puppet_forward", "render_frames", "vertex_normals",
]

#: What each half of a comparison is called.
METHOD_TITLES = {"dqs": "DQS", "lbs": "LBS", "nearest": "nearest bone"}
BONE_RGB = (0.10, 0.30, 0.95)
JOINT_RGB = (0.95, 0.85, 0.25)
#: Shell opacity when the skeleton is drawn inside it.
SKELETON_SHELL_ALPHA = 0.3
#: Bone capsule radius relative to the shell's rest thickness (median vertex distance from the
#: bones): thin enough to read as a skeleton inside the shell, thick enough to see at 160 px.
BONE_RADIUS_FRACTION = 0.3
JOINT_RADIUS_FRACTION = 0.5
#: Vertices sampled to estimate the shell's thickness (the median needs no more).
THICKNESS_SAMPLES = 2000

#: A face normal shorter than this (m^2, twice the area) adds nothing; a vertex whose summed
#: normal is this short (a collapsed LBS pinch) keeps a zero normal rather than noise.
DEGENERATE_AREA_M2 = 1e-18

#: Facets of the skeleton's capsules and balls in fast mode (MuJoCo's defaults are 28 x 16): a
#: bone a few pixels wide looks the same, and llvmpipe draws the skeleton about twice as fast.
FAST_SLICES, FAST_STACKS = 12, 6


@dataclass(frozen=True)
class RenderOptions:
    """How frames look. ``width`` x ``height`` pixels per panel; ``shell_alpha`` None = 1, or
    SKELETON_SHELL_ALPHA with the skeleton; ``view``: the camera preset and overrides; ``shadows``: the key
    light's shadow on the floor; ``fast``: no reflections or multisampling, a coarser skeleton."""

    width: int = 640
    height: int = 480
    skeleton: bool = False
    shell_alpha: float | None = None
    shell_rgb: tuple[float, float, float] = SHELL_RGB
    fast: bool = True
    view: View = View()
    shadows: bool = True
    strain: float | None = None  # a stretch limit: paint the shell by its strain (skin_preview.strain_paint)

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or not 16 <= value <= 8192:
                raise ValueError(f"{name}: expected whole pixels in 16..8192, got {value!r}")
        if self.shell_alpha is not None and not 0.0 < self.shell_alpha <= 1.0:
            raise ValueError(f"shell_alpha: expected a number in (0, 1], got {self.shell_alpha!r}")
        if self.strain is not None and not self.strain > 1.0:
            raise ValueError(f"strain: expected a stretch limit > 1, got {self.strain!r}")

    @property
    def alpha(self) -> float:
        if self.shell_alpha is not None:
            return float(self.shell_alpha)
        return SKELETON_SHELL_ALPHA if self.skeleton else 1.0


# --------------------------------------------------------------------------- geometry


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of a triangle mesh.

    vertices : (V, 3) float, faces : (F, 3) int counter-clockwise from outside.
    returns : (V, 3) float64; zero for a vertex in no face or whose faces cancel.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    fn = np.cross(b - a, c - a)  # (F, 3), length = twice the area
    n = np.zeros_like(v)
    for axis in range(3):
        for corner in range(3):
            n[:, axis] += np.bincount(f[:, corner], weights=fn[:, axis], minlength=len(v))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > DEGENERATE_AREA_M2)


def _thickness(rig: Rig, shell: ShellMesh) -> float:
    """Median distance of (a sample of) the rest shell's vertices from the bones, metres."""
    step = max(1, shell.n_vertices // THICKNESS_SAMPLES)
    d = bone_distances(shell.vertices[::step], rig).min(axis=1)
    thick = float(np.median(d)) if len(d) else 0.0
    if thick <= 0.0:  # a shell that lies on its bones: fall back to its size
        thick = 0.01 * float(np.linalg.norm(np.ptp(framing_points(rig, shell), axis=0))) or 0.01
    return thick


def puppet_forward(rig: Rig) -> np.ndarray:
    """The puppet's front (3,): its root bone's normal at rest (x when it has no bones)."""
    return rig.rest()[0, :3, 1] if rig.n_bones else np.array([1.0, 0.0, 0.0])


# --------------------------------------------------------------------------- scene


def import_mujoco():
    """MuJoCo, imported with a headless GL backend chosen (EGL when there is no display and no MUJOCO_GL).

    The preview imports it before it opens its output file, so a signal during the (half-second) import
    does not land inside a C extension's initialisation."""
    # As sim.model.ensure_headless_gl (skin_preview may import only kinematics): EGL when there is
    # no display and the user chose no backend; it must be set before mujoco is first imported.
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    import mujoco

    return mujoco


def _vertex_spacing(shell: ShellMesh) -> float:
    """The shell's median edge length at rest, m (a sample of its faces; 1 cm for a shell without faces)."""
    faces = shell.faces[:: max(1, len(shell.faces) // THICKNESS_SAMPLES)]
    if not len(faces):
        return 0.01
    v = shell.vertices
    return float(np.median(np.linalg.norm(v[faces[:, 0]] - v[faces[:, 1]], axis=1))) or 0.01


def _build_spec(rig: Rig, shell: ShellMesh, options: RenderOptions, frame: np.ndarray, mujoco, aim=None):
    """The preview's MjSpec, its floor shadow (None without ``options.shadows``) and strain paint (None without
    ``options.strain``); the camera frames ``aim``
    (default ``frame``), the floor and lights sit round ``frame``."""
    spec = mujoco.MjSpec()
    spec.modelname = f"{rig.name}_shell_preview"
    lo, hi = frame.min(axis=0), frame.max(axis=0)
    size = float(np.linalg.norm(hi - lo)) or 1.0
    spec.stat.extent = size
    spec.stat.center = 0.5 * (lo + hi)
    vis = spec.visual
    vis.global_.offwidth = int(options.width)  # the offscreen buffer: one panel
    vis.global_.offheight = int(options.height)
    if options.fast:
        vis.quality.offsamples = 0
        vis.quality.numslices, vis.quality.numstacks = FAST_SLICES, FAST_STACKS
    forward = puppet_forward(rig)
    shadow = add_studio(spec, frame, forward, options.shadows, mujoco, texel_m=_vertex_spacing(shell),
                        n_vertices=shell.n_vertices)
    camera = look_at_points(frame if aim is None else aim, forward, options.width / options.height, options.view)
    vis.global_.fovy = camera.fovy_deg
    spec.worldbody.add_camera(name="preview", pos=camera.pos, xyaxes=camera.xyaxes, fovy=camera.fovy_deg)
    world = spec.worldbody

    paint = _add_shell_skin(spec, shell, options, mujoco)

    if options.skeleton:
        thick = _thickness(rig, shell)
        bone_r, joint_r = BONE_RADIUS_FRACTION * thick, JOINT_RADIUS_FRACTION * thick
        for bone in rig.bones:
            body = world.add_body(name=f"bone:{bone.name}", mocap=True)
            if bone.length > bone_r:
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, bone.length, 0, 0],
                              size=[bone_r, 0, 0], rgba=[*BONE_RGB, 1.0], contype=0, conaffinity=0)
            if bone.joint >= 0 or bone.length <= bone_r:
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[joint_r, 0, 0], rgba=[*JOINT_RGB, 1.0],
                              contype=0, conaffinity=0)
    return spec, shadow, paint


def _add_shell_skin(spec, shell: ShellMesh, options: RenderOptions, mujoco) -> StrainPaint | None:
    """The shell as a skin on the world body; with ``options.strain``, on its own corners with the strain texture
    (returned, to be redrawn each frame)."""
    vertices, faces, paint, extra = shell.vertices, shell.faces, None, {}
    if options.strain is not None:
        paint = StrainPaint(shell.vertices, shell.faces, options.strain)
        spec.add_texture(name="strain", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                         rgb1=[1.0, 1.0, 1.0], rgb2=[1.0, 1.0, 1.0], width=paint.cols, height=paint.rows)
        spec.add_material(name="strain", textures=["", "strain"], texrepeat=[1.0, 1.0], texuniform=False,
                          rgba=[*STRAIN_RGB, options.alpha], specular=0.2, shininess=0.2)
        vertices, faces = paint.corners(shell.vertices), paint.corner_faces()
        extra = {"texcoord": paint.texcoords().astype(np.float32).ravel().tolist(), "material": "strain"}
    V = len(vertices)
    rgb = STRAIN_RGB if paint is not None else options.shell_rgb
    spec.add_skin(name="shell", vert=vertices.astype(np.float32).ravel().tolist(),
                  face=faces.astype(np.int32).ravel().tolist(), bodyname=["world"], bindpos=[0.0, 0.0, 0.0],
                  bindquat=[1.0, 0.0, 0.0, 0.0], vertid=[list(range(V))], vertweight=[[1.0] * V],
                  rgba=[*rgb, options.alpha], **extra)
    return paint


def _gl_context_class(mujoco):
    """The GLContext class of the backend MUJOCO_GL names, imported now.

    ``mujoco.GLContext`` (what ``mujoco.Renderer`` uses) is fixed when mujoco is first imported:
    a process that imported mujoco before MUJOCO_GL was set (a test module's
    ``importorskip("mujoco")``) would get GLFW, which needs a display and aborts without one.
    """
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        GLContext = mujoco.GLContext
    return GLContext


class ShellRenderer:
    """Renders one rig's shell (and skeleton) offscreen; a context manager that frees the GL context.

    MuJoCo's rendering pipeline as ``mujoco.Renderer`` runs it (``mjv_updateScene``,
    ``mjr_render``, ``mjr_readPixels`` into an offscreen buffer), on a GL context of the backend
    that MUJOCO_GL names at construction (see :func:`_gl_context_class`). ``frame (N, 3)`` are the
    points the camera frames and the floor sits under (default :func:`framing_points` of the rest pose).

    >>> with ShellRenderer(rig, shell, RenderOptions(width=320, height=240)) as r:
    ...     image = r.render(vertices, rig.forward(angles))   # (240, 320, 3) uint8
    """

    def __init__(self, rig: Rig, shell: ShellMesh, options: RenderOptions | None = None, frame=None, aim=None):
        mujoco = import_mujoco()
        self._mujoco = mujoco
        self._gl = self._context = None
        self.rig, self.shell = rig, shell
        self.options = options or RenderOptions()
        frame = framing_points(rig, shell) if frame is None else np.asarray(frame, dtype=np.float64)
        if frame.ndim != 2 or frame.shape[1:] != (3,) or len(frame) == 0 or not np.all(np.isfinite(frame)):
            raise ValueError(f"frame: expected finite points of shape (N, 3), N >= 1, got {frame.shape}")
        aim = None if aim is None else np.asarray(aim, dtype=np.float64).reshape(-1, 3)
        spec, self._shadow, self._paint = _build_spec(rig, shell, self.options, frame, mujoco, aim)
        self.model = spec.compile()
        if self._paint is not None:
            texture = self.model.texture("strain")
            size = self._paint.rows * self._paint.cols * 3
            self._paint_texels = slice(int(texture.adr[0]), int(texture.adr[0]) + size)
            self._paint_id = texture.id
        if self._shadow is not None:
            texture = self.model.texture("shadow")
            size = self._shadow.rows * self._shadow.cols * 3
            self._shadow_texels = slice(int(texture.adr[0]), int(texture.adr[0]) + size)
            self._shadow_id = texture.id
        self.data = mujoco.MjData(self.model)
        self._mocap = (np.array([self.model.body_mocapid[self.model.body(f"bone:{b.name}").id] for b in rig.bones])
                       if self.options.skeleton else None)
        width, height = self.options.width, self.options.height
        try:
            self._gl = _gl_context_class(mujoco)(width, height)
            self._gl.make_current()
            self._context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        except Exception as exc:  # no EGL / OSMesa / display: say how to get one
            self.close()
            raise RuntimeError(f"offscreen rendering is unavailable ({type(exc).__name__}: {exc}); install an EGL "
                               "driver (Mesa libegl1) or set MUJOCO_GL=osmesa") from exc
        self._scene = mujoco.MjvScene(self.model, maxgeom=max(100, 2 * self.model.ngeom))
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False  # no light casts one: skin_preview.shadow
        if self.options.fast:
            self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self.model.camera("preview").id
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mj_forward(self.model, self.data)  # places the camera and light (mj_camlight) once

    def __enter__(self) -> ShellRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        gl, context = self._gl, self._context
        self._gl = self._context = None
        if context is not None:
            if gl is not None:
                gl.make_current()
            context.free()
        if gl is not None:
            gl.free()

    def render(self, vertices, world=None) -> np.ndarray:
        """One frame.

        vertices : (V, 3) float, the deformed shell, world metres.
        world : (B, 4, 4) float, posed bone matrices; needed (and only used) with the skeleton.
        returns : (H, W, 3) uint8, a new array.
        """
        mujoco = self._mujoco
        if self._context is None:
            raise RuntimeError("render() after close()")
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != self.shell.vertices.shape:
            raise ValueError(f"vertices: expected shape (V, 3) = {self.shell.vertices.shape}, got {v.shape}")
        if self._mocap is not None:
            if world is None:
                raise ValueError("world: the skeleton needs the posed bone matrices (B, 4, 4)")
            world = np.asarray(world, dtype=np.float64)
            self.data.mocap_pos[self._mocap] = world[:, :3, 3]
            self.data.mocap_quat[self._mocap] = quat_from_matrix_impl(world[:, :3, :3])
            mujoco.mj_kinematics(self.model, self.data)
        self._gl.make_current()
        scene = self._scene
        mujoco.mjv_updateScene(self.model, self.data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        normals = vertex_normals(v, self.shell.faces)
        if self._paint is not None:  # the painted skin is on the triangles' own corners
            self.model.tex_data[self._paint_texels] = self._paint.texels(v).ravel()
            mujoco.mjr_uploadTexture(self.model, self._context, self._paint_id)
            drawn, normals = self._paint.corners(v), self._paint.corners(normals)
        else:
            drawn = v
        scene.skinvert[:] = drawn.astype(np.float32).ravel()
        scene.skinnormal[:] = normals.astype(np.float32).ravel()
        if self._shadow is not None:
            self.model.tex_data[self._shadow_texels] = self._shadow.image(v).ravel()
            mujoco.mjr_uploadTexture(self.model, self._context, self._shadow_id)
        mujoco.mjr_render(self._rect, scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()  # OpenGL's rows run bottom to top


# --------------------------------------------------------------------------- shows


def render_frames(rig: Rig, shell: ShellMesh, angles, methods: Sequence[str] = ("dqs",),
                  options: RenderOptions | None = None, frame=None, aim=None,
                  on_frame: Callable[[int], None] | None = None, chunk: int = 16) -> Iterator[np.ndarray]:
    """Render poses one frame at a time (a generator: frames are not all kept).

    angles : (T, J) float, radians. methods : skinning methods; two or more give side-by-side
    panels labelled with the method (:data:`METHOD_TITLES`), ``(H, len(methods) W, 3)``. ``frame (N, 3)``:
    the points the floor sits under, default :func:`framing_points` over all of ``angles`` (one fixed camera for the
    whole run); ``aim (M, 3)``: the points the camera frames, default ``frame``.
    ``on_frame(i)`` is called after frame i (for a progress bar). Poses are skinned ``chunk`` frames
    at a time.
    """
    angles = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    rest = rig.rest()
    frame = np.concatenate([framing_points(rig, shell, angles, m) for m in methods]) if frame is None else frame
    titles = [METHOD_TITLES.get(m, m) for m in methods]
    with ShellRenderer(rig, shell, options, frame, aim) as renderer:
        for start in range(0, len(angles), chunk):
            posed = rig.forward(angles[start:start + chunk])
            deformed = [pose(shell, rest, posed, m) for m in methods]  # skinned, and the rig's cages
            for k in range(len(posed)):
                panels = [renderer.render(d[k], posed[k]) for d in deformed]
                yield panels[0] if len(panels) == 1 else side_by_side(panels, titles)
                if on_frame is not None:
                    on_frame(start + k)
