"""Entity paths, timelines, series labels and the default blueprint of a Frazil recording.

Live recording and `frazil-record convert` write the same paths (docs/viewer.md):

| path | archetype | when |
|---|---|---|
| `particles` | Points3D: positions, colours (speed), radii (logged when they change) | every frame |
| `slice` | Points3D of the particles cut by the plane y = y_mid: abs(y - y_mid) < R | every frame |
| `series/<name>` | Scalars, one entity per statistic name (e.g. `series/kinetic_energy`) | every statistics message |
| `status` | TextLog of the job's state changes | on change |
| `job` | TextDocument (markdown: colour scale, slice plane, the job JSON) | static |
| `cor_profile` | LineStrips2D of e(v0), particle-particle (+ `cor_profile/wall`) | static |
| `colorbar` | Image of the speed colour scale | static |
| `domain` | LineStrips3D outline of the ground footprint | static |
| `domain/slice_plane` | LineStrips3D outline of the plane y = y_mid, ground to cloud top | static |

Timelines: `sim_time` (a duration, the message's simulated time in s) and `step`.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Optional

import rerun.blueprint as rrb

from frazil_proto import diagnostics

from . import impact_plots

APPLICATION_ID = "frazil"
TIMELINE_TIME = "sim_time"
TIMELINE_STEP = "step"

PARTICLES = "particles"
SLICE = "slice"
SERIES = "series"
STATUS = "status"
JOB = "job"
COR_PROFILE = "cor_profile"
COLORBAR = "colorbar"
DOMAIN = "domain"
SLICE_PLANE = "domain/slice_plane"

# Statistics that are the timelines themselves, not series.
INDEX_NAMES = ("time", "step")

# Units of the engine's diagnostics, for labels: proto/diagnostics.json, the one list.
UNITS = {name: s.unit for name, s in diagnostics.series().items() if name not in INDEX_NAMES}

# The time-series panels of the default blueprint: title, series shown.
PANELS = (
    ("Kinetic energy [J]", ("kinetic_energy", "kinetic_energy_translational", "kinetic_energy_rotational")),
    ("Mean speed [m/s]", ("mean_speed",)),
    ("Packing fraction [1]", ("packing_fraction", "packing_fraction_p99")),
    ("Coordination number [1]", ("coordination_number",)),
    ("Energy ledger [J]: work of gravity = kinetic + elastic + dissipated + residual",
     ("work_gravity", "kinetic_energy", "elastic_energy_normal", "elastic_energy_tangential",
      "dissipated_normal_damping", "dissipated_tangential_damping", "dissipated_friction_slip",
      "dissipated_tangential_stiffness", "dissipated_rolling", "energy_residual")),
)

_BAD = re.compile(r"[^A-Za-z0-9_\-.]")


def series_path(name: str) -> str:
    """The entity path of one statistic; characters rerun treats specially become '_'."""
    return f"{SERIES}/{_BAD.sub('_', name) or '_'}"


def series_label(name: str) -> str:
    unit = UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def view_titles(speed_max: float) -> dict:
    return {
        "particles": f"Particles, colour = speed (viridis, 0 to {speed_max:g} m/s)",
        "slice": "Central slice: particles with |y - y_mid| < R",
        "colorbar": f"Speed colour scale: 0 m/s (left) to {speed_max:g} m/s (right, and faster)",
    }


@dataclass(frozen=True)
class Scene:
    """What the default cameras frame: the ground footprint (m), the top of the inserted
    cloud (m, z up) and the slice plane's y."""
    size_x: float
    size_y: float
    top: float
    y_mid: float


# The overview eye: from the -x, -y side, this far above the horizon, at this many times the
# scene's largest extent from its centre (the whole cloud and footprint in view, as the
# screenshots of docs/viewer.md show it).
EYE_AZIMUTH_DEG = -125.0
EYE_ELEVATION_DEG = 28.0
EYE_DISTANCE = 1.9


def eye_controls(scene: Scene) -> tuple[rrb.EyeControls3D, rrb.EyeControls3D]:
    """The default cameras (orbital, z up) of the 3D view and of the slice view: the first
    looks at the middle of the cloud from above one corner; the second faces the plane
    y = y_mid from -y, as the paper's Figure 2c-d shows the slice."""
    target = [0.5 * scene.size_x, 0.5 * scene.size_y, 0.5 * scene.top]
    extent = max(scene.size_x, scene.size_y, scene.top)
    az, el = math.radians(EYE_AZIMUTH_DEG), math.radians(EYE_ELEVATION_DEG)
    d = EYE_DISTANCE * extent
    eye = [target[0] + d * math.cos(el) * math.cos(az), target[1] + d * math.cos(el) * math.sin(az),
           target[2] + d * math.sin(el)]
    overview = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=eye, look_target=target, eye_up=[0, 0, 1])
    face = [0.5 * scene.size_x, scene.y_mid, 0.5 * scene.top]
    slice_eye = [face[0], face[1] - 1.2 * max(scene.size_x, scene.top), face[2]]
    facing = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=slice_eye, look_target=face, eye_up=[0, 0, 1])
    return overview, facing


def default_blueprint(speed_max: float, scene: Optional[Scene] = None) -> rrb.Blueprint:
    """The 3D view and the central slice side by side over the speed colour bar; below them
    the status log (tabbed with the job document, all series and the impact bar charts) and
    the COR profile; on the right the time-series panels of PANELS. With `scene` (known once the job document
    is) the two 3D views get their default cameras (eye_controls); without, rerun's own."""
    titles = view_titles(speed_max)
    eyes = eye_controls(scene) if scene is not None else (None, None)
    particles = rrb.Spatial3DView(name=titles["particles"], origin="/",
                                  contents=[f"+ /{PARTICLES}", f"+ /{DOMAIN}/**"], eye_controls=eyes[0])
    slice_view = rrb.Spatial3DView(name=titles["slice"], origin="/", contents=[f"+ /{SLICE}", f"+ /{SLICE_PLANE}"],
                                   eye_controls=eyes[1])
    colorbar = rrb.Spatial2DView(name=titles["colorbar"], origin=f"/{COLORBAR}",
                                 visual_bounds=rrb.VisualBounds2D(x_range=[-24.0, 280.0], y_range=[-3.0, 30.0]))
    cor = rrb.Spatial2DView(name="COR profile e(v0), v0 in m/s", origin="/",
                            contents=[f"+ /{COR_PROFILE}/**"],
                            visual_bounds=rrb.VisualBounds2D(x_range=[-0.45, 3.35], y_range=[-1.12, 0.14]))
    legend = rrb.PlotLegend(corner=rrb.Corner2D.LeftTop)
    panels = [rrb.TimeSeriesView(name=title, origin=f"/{SERIES}", plot_legend=legend,
                                 contents=[f"+ /{series_path(n)}" for n in names])
              for title, names in PANELS]
    tabs = rrb.Tabs(
        rrb.TextLogView(name="Status", origin=f"/{STATUS}"),
        rrb.TextDocumentView(name="Job", origin=f"/{JOB}"),
        rrb.TimeSeriesView(name="All series", origin=f"/{SERIES}", plot_legend=legend),
        *impact_plots.views(),  # the window's new contacts by |v_n| and by e (bar charts)
    )
    left = rrb.Vertical(rrb.Horizontal(particles, slice_view, column_shares=[1.1, 1.0]), colorbar,
                        rrb.Horizontal(tabs, cor, column_shares=[1.4, 1.0]),
                        row_shares=[5.0, 0.8, 2.6])
    right = rrb.Vertical(*panels, row_shares=[1.0] * (len(panels) - 1) + [1.9])
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3.0, 2.0]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )
