# Numerical substructure of a two-span bridge deck on two physical piers (SI units).
# The deck's lateral motion at the two pier tops is the NS (2 DOFs); each pier is a specimen
# on its own actuator, between the deck and the lab floor (relative interface motion).
# Illustrative lab-scale values: deck mass lumped at the piers, end abutments as springs,
# the deck's own stiffness coupling the two piers; unequal so both modes are excited.
name: two_pier_bridge_deck
dof_names: [pier_1_top, pier_2_top]
M: [1000.0, 1500.0]                 # kg (a list: the diagonal)
K: [[1.2e6, -8.0e5],                # N/m: abutment 4e5 + deck 8e5 | deck coupling
    [-8.0e5, 1.4e6]]                #      deck coupling | abutment 6e5 + deck 8e5
damping_ratios: [0.02, 0.02]        # classical modal damping of the deck
interface_dofs: [pier_1_top, pier_2_top]   # actuator_1, actuator_2
interface_motion: relative
