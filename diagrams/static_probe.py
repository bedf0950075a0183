"""Posed indentation: the probe placed at given depths, forces from the scene graph, no dynamics.

The paper built its ground truth by probing every grid point; this does the
same without simulating the robot. The world is rebuilt as a continuous
plant (time step 0: its contact results are computed from the posed state,
where a discrete plant reports those of its last step), with the same
tissue, features and probe; the ball's centre is posed by the robot's three
joint positions and the contact force is Drake's hydroelastic force at zero
velocity (no dissipation term).

Frames: W the world (= the robot frame R), B the ball's centre.
"""

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from systems.estimation.stiffness import fit_stiffness
from systems.sensors import tool_contact_wrench

# The paper's probe: 10 steps of 0.3 mm from the zero-force contact.
PAPER_DEPTHS = np.arange(1, 11) * 0.3e-3


class StaticProbe:
    """Contact forces on the probe ball posed in a world built by ``build``.

    Args:
        build: Called with a (not finalized) MultibodyPlant; adds the robot
            and the tissue and returns (robot model instance, tissue) - e.g.
            ``models.scenarios.populate_world`` bound to a scenario.
        probe_radius: The ball's radius, m.
        meshcat: A Meshcat to draw posed probes on (``show``), or None.
    """

    def __init__(self, build, probe_radius, meshcat=None):
        builder = DiagramBuilder()
        self.plant, self.scene_graph = AddMultibodyPlant(
            MultibodyPlantConfig(time_step=0.0, contact_model="hydroelastic_with_fallback"),
            builder,
        )
        self.robot, self.tissue = build(self.plant)
        self.plant.Finalize()
        if meshcat is not None:
            from diagrams.probing import AddVisualization

            # Drawn only when asked (``show``): a period longer than any run.
            AddVisualization(builder, self.plant, self.scene_graph, meshcat, 1e9)
        self.meshcat = meshcat
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        self.probe_radius = probe_radius
        self._results = self.plant.get_contact_results_output_port()
        tool = self.plant.GetBodyByName("tool", self.robot)
        self._tool = tool.index()
        self._tool_geometries = set(self.plant.GetCollisionGeometriesForBody(tool))

    def force(self, p_WB):
        """Force of the tissue on the ball with its centre at ``p_WB``, N (in W)."""
        return self._force(self.plant_context, p_WB)

    def _force(self, plant_context, p_WB):
        self.plant.SetPositions(plant_context, self.robot, np.asarray(p_WB, dtype=float))
        results = self._results.Eval(plant_context)
        return tool_contact_wrench(results, self._tool_geometries, self._tool, p_WB)[1]

    def query(self):
        """Posed queries on a context of their own (``force`` like this one's):
        a system that poses the probe from its update owns its context
        rather than changing this object's."""
        return PosedQuery(self)

    def show(self, p_WB, t):
        """Draw the probe posed at ``p_WB`` with its contact, at time ``t``
        (the frame's time in a Meshcat recording)."""
        if self.meshcat is None:
            return
        self.force(p_WB)
        self.context.SetTime(t)
        self.diagram.ForcedPublish(self.context)

    def pressure_gradient(self, p_WS, n_W, depth=2e-3, geometry=None):
        """The tissue's pressure gradient along -n under a posed probe, Pa/m.

        The area-weighted mean, over the contact surface with ``geometry``
        (default: the organ), of the gradient of that geometry's pressure
        field along the inward normal: Drake's E / H where the field is
        exact, lower where a boundary face (side wall, bottom) is nearer than
        the top. This is the material stiffness the tissue presents,
        independent of the contact's geometry (the line-fit slope also
        follows the surface's curvature).
        """
        geometry = geometry or self.tissue.name
        n = np.asarray(n_W, dtype=float) / np.linalg.norm(n_W)
        self.force(np.asarray(p_WS, dtype=float) + (self.probe_radius - depth) * n)
        results = self._results.Eval(self.plant_context)
        inspector = self.scene_graph.model_inspector()
        total, weight = 0.0, 0.0
        for i in range(results.num_hydroelastic_contacts()):
            surface = results.hydroelastic_contact_info(i).contact_surface()
            if inspector.GetName(surface.id_M()) == geometry and surface.HasGradE_M():
                grad = surface.EvaluateGradE_M_W
            elif inspector.GetName(surface.id_N()) == geometry and surface.HasGradE_N():
                grad = surface.EvaluateGradE_N_W
            else:
                continue
            for f in range(surface.num_faces()):
                a = surface.area(f)
                total += a * float(-grad(f) @ n)
                weight += a
        return total / weight if weight else float("nan")

    def indent(self, p_WS, n_W, depths=PAPER_DEPTHS):
        """Forces with the ball pressed ``depths`` along -n from touching at p_WS.

        Args:
            p_WS: (3,) surface point, m.
            n_W: (3,) outward unit surface normal there.
            depths: (k,) indentation depths, m.

        Returns:
            (k, 3) forces on the ball, N.
        """
        n = np.asarray(n_W, dtype=float) / np.linalg.norm(n_W)
        touch = np.asarray(p_WS, dtype=float) + self.probe_radius * n
        return np.array([self.force(touch - d * n) for d in depths])

    def stiffness(self, p_WS, n_W, depths=PAPER_DEPTHS):
        """The paper's line-fit stiffness of a posed probe, N/m (NaN if no fit)."""
        n = np.asarray(n_W, dtype=float) / np.linalg.norm(n_W)
        fit = fit_stiffness(depths, self.indent(p_WS, n, depths) @ n)
        return fit.slope_N_per_m if fit.valid else float("nan")


class PosedQuery:
    """``force(p_WB)`` of a ``StaticProbe``'s world on a context of its own."""

    def __init__(self, probe):
        self._probe = probe
        self._context = probe.diagram.CreateDefaultContext()
        self._plant_context = probe.plant.GetMyContextFromRoot(self._context)

    def force(self, p_WB):
        """Force of the tissue on the ball with its centre at ``p_WB``, N (in W)."""
        return self._probe._force(self._plant_context, p_WB)
