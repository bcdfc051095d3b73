"""The policy's observation (SPEC §1): one home for its shape, which the env, the network, the
model files, the replay memory, the camera stream and the runner all import. Python 3.6."""

FRAME_SIZE = 84  # pixels, square: each frame is 84x84 grayscale (paper)
STACK = 4  # frames per observation, oldest first, 0.1 s apart (paper)
SHAPE = (STACK, FRAME_SIZE, FRAME_SIZE)  # uint8, what a model takes per sample
