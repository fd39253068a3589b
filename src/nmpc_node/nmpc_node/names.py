"""The NMPC's own topic: its estimator's LSTM state (engine_common.topics' convention for a
controller's state, /<name>/state), which the NMPC reads and the supervisor watches."""
from engine_common import topics

STATE = topics.controller_state("nmpc")
# what the supervisor subscribes to it as (a watched topic names its type)
WATCHED_STATE = f"{STATE}=engine_interfaces/msg/LstmState"
