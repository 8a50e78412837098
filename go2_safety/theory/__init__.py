"""Theory toolkit of the paper (Sections III-VII and the appendices).

- :mod:`.bounds`: time-to-failure (Def. 3), closed-loop feasibility (Prop. 1, Thm. 3 with
  condition (8)), ISSf (Thm. 4), Ville (Thm. 5), Freedman (Thm. 6), the concave Jensen
  correction (Prop. 2) and the Cantelli union bound (Thm. 8).
- :mod:`.worst_case`: the worst-case safety-decrement closed loop of the proofs (Appx. A, B).
- :mod:`.kalman`: linear Kalman filter and the constant-velocity obstacle model.
- :mod:`.risk`: online K-step exit-probability monitor (Thms. 5-6) for the pipeline.
- :mod:`.sup_mario`: MPC+DCBF on the Kalman belief mean (Section VII-A).
- :mod:`.fig2`: ``go2-safety paper fig2``.
"""
