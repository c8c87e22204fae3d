# One named tensor of a liayn_msgs/Weights parameter set.

string name                 # the parameter's name in its set, e.g. "l0.weight"
uint32[] shape              # its dimensions, outermost first; [] is a scalar
string dtype                # the element type of `data`; "float32" is the only one for now
float32[] data              # the values in row-major (C) order: prod(shape) of them
