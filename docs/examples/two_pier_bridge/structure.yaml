# Numerical substructure of a two-span bridge deck on two physical piers (SI units).
# The deck's lateral motion at the two pier tops is the NS (2 DOFs); each pier is a specimen
# on its own actuator, between the deck and the lab floor (relative interface motion).
# Illustrative lab-scale values: deck mass lumped at the piers, end abutments as springs,
# the deck's own stiffness coupling the two piers; unequal so both modes are excited. With
# the piers (the benchmark specimen, 1.19e6 N/m each) the modes are at 4.3 and 6.3 Hz. A deck
# much more flexible than this makes the piers carry most of the stiffness, and the test
# becomes delay-sensitive: a lag of a millisecond then shifts the damping by about 1 %.
name: two_pier_bridge_deck
dof_names: [pier_1_top, pier_2_top]
M: [4000.0, 6000.0]                 # kg (a list: the diagonal)
K: [[4.0e6, -2.0e6],                # N/m: abutment 2e6 + deck 2e6 | deck coupling
    [-2.0e6, 5.0e6]]                #      deck coupling | abutment 3e6 + deck 2e6
damping_ratios: [0.02, 0.02]        # classical modal damping of the deck
interface_dofs: [pier_1_top, pier_2_top]   # actuator_1, actuator_2
interface_motion: relative
