"""The network: architecture (:mod:`.model`, with its torch-free :mod:`.config`), loss,
the input convention (:mod:`.inputs`), weights files (:mod:`.weights`, their meta in
:mod:`.meta`) and ONNX export (:mod:`.export`). Modules that need torch import it
themselves, so ``kalicalib.network.config`` / ``.meta`` / ``.inputs`` work without it."""
