# The filtered terrain after a step (a belief over the classes carried from step to step), on
# terrain/estimate; one message per terrain/step message.

# stamp: the end of the step it follows (that step's header.stamp)
std_msgs/Header header
# the step it follows
builtin_interfaces/Time start
builtin_interfaces/Time end

# the terrain believed; "unknown" after a run of steps the novelty score calls unlike training
string terrain
# the belief in it
float64 probability
# steps since the estimate last changed (0 on the step it changed)
uint32 steps_since_change

# the terrain properties (the node's properties_path table: a friction coefficient, a stiffness, a
# speed limit, ...): each terrain's values weighted by the belief in it, the table's conservative
# "unknown" row while the terrain is unknown; empty without a table
string[] property_names
float64[] property_values
