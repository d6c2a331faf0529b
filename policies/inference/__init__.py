"""What a deployed policy needs at run time: the observation vector, the action head and the
checkpoint loader (numpy inference). Training imports these; these never import training."""
