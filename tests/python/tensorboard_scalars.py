"""Prints every scalar of the TensorBoard event files in a directory as JSON, read by
TensorBoard's own loader (what `tensorboard --logdir` reads with): {tag: [[step, value], ...]}."""
import json
import sys

from tensorboard.backend.event_processing import event_accumulator

acc = event_accumulator.EventAccumulator(
    sys.argv[1], size_guidance={event_accumulator.SCALARS: 0}
)
acc.Reload()
print(
    json.dumps(
        {
            tag: [[e.step, e.value] for e in acc.Scalars(tag)]
            for tag in acc.Tags()["scalars"]
        }
    )
)
