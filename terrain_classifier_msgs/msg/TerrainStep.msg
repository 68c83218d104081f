# One gait step (or fixed window) classified by classifier_node, on terrain/step.

# stamp: the step's end, the time of its data (the sensors' header stamps, not the node's clock);
# frame_id: the robot file's robot name
std_msgs/Header header
# the step's first and last sample times (end equals header.stamp)
builtin_interfaces/Time start
builtin_interfaces/Time end
# samples of the robot file's clock source in the step
uint32 samples

# the class; "unknown" when its probability is below the node's min_confidence parameter, when the
# novelty score calls the step unlike every training terrain, or when no model has the sources left
string terrain
# the model's probability of that class
float64 probability
# every class of the model, in the model's order, and its probability (they sum to 1)
string[] classes
float64[] probabilities

# how unlike the training terrains the step is (the model's novelty score; above the model's
# threshold the step is "unknown"); has_novelty false, novelty 0: the model has no novelty check,
# or the step was classified by a fallback
bool has_novelty
float64 novelty

# which model classified it: "primary"; with a source silent, the fallback trained without it
# (degraded true, silent naming the sources); "none" when no model fits the sources left
string model
bool degraded
string[] silent
