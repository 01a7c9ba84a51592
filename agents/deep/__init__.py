"""Deep agents: Keras 3 models on TensorFlow. Importing anything below here imports TensorFlow."""
