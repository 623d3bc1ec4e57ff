"""Slow reference forms used only by the tests (the library keeps the fast forms).

* `denoc`, `denoc_chain`: the DeNOC blocks samples-first with the matrices A, P, M, N, and the
  inverse dynamics and mass matrix of a generic open chain;
* `rps`: the 3-RPS dynamics subsystem by subsystem (`link_states`, `subsystems`,
  `inverse_dynamics`), against which the fast `tripteron_rps.rps.dynamics` is tested;
* `closed_loop`: a closed-loop reference engine from Pinocchio's frames (for the generic engines);
* `own_mechanism`: the closures of the catalogue's own mechanisms solved independently.
"""
