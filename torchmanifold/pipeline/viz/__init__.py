"""Figures of a learnt manifold, one module each: its tangent field (after Fig. 8(d) of the
paper), geodesic paths planned on it (after Fig. 10(c)) and paths around obstacles (Fig. 11).

The figure is a :class:`matplotlib.figure.Figure` built without pyplot, so it needs no display and
does not touch the caller's backend; ``fig.savefig("x.png")`` renders it with Agg.

- D = 3 (the planar arm): a 3-D scatter of the states in joint space with the d orthonormal
  tangent vectors of H_θ drawn at each (blue, green, ...).
- D > 3 (KUKA, NAO): the same in the first three principal components of the states. The arrows
  are the orthonormal tangent vectors projected onto those components, so an arrow is short where
  that tangent direction leaves the plotted 3-D subspace. The axis labels give the share of the
  states' variance each component holds.
- D = 2: a 2-D quiver plot.

:func:`geodesic_figure` draws planned paths in the same coordinates (joint space for D <= 3, the
training states' first three principal components for D > 3) over the training states, with the
paths' task-space images in a second panel.

Modules: :mod:`.common` (principal axes, axis labels), :mod:`.tangents` (:func:`tangent_figure`),
:mod:`.geodesics` (:func:`geodesic_figure`), :mod:`.obstacles` (:func:`obstacle_figure`).
"""
