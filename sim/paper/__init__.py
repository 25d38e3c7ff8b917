"""The paper's evaluation reproduced in simulation (``cfstream report``): figures and
summary. Not on the runtime path: nothing that streams a move imports it."""
