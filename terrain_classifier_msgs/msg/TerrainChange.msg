# The filtered terrain changed, on terrain/change (once per change).

# stamp: the end of the step at which the estimate changed
std_msgs/Header header
# the step it changed on
builtin_interfaces/Time start
builtin_interfaces/Time end
# the terrain before and after
string previous
string terrain
