"""C source generated from the contract: the firmware's shared headers (:mod:`.headers`)."""
