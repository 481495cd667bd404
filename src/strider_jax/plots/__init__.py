"""Figures of single steps and of sweep results (matplotlib, Agg backend, never shown).

``step`` draws one simulated step (it uses the model's JAX kinematics); ``heatmap``,
``pairs`` and ``oat`` read result tables only and import no JAX. Every function returns
a :class:`matplotlib.figure.Figure`.
"""
