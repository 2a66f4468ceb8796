"""Heterogeneous decentralized data fusion (ddf-math.md; paper eqs. 4 and 6).

- :mod:`.messages`: the :class:`FusionMessage` value and its validation (typed errors);
- :mod:`.hs_cf`: channel-filter fusion (§5.1), CF updates on receipt / acknowledgement;
- :mod:`.hs_ci`: heterogeneous covariance intersection (§7);
- :mod:`.conservative`: conservative filtering (§6);
- :mod:`.prediction`: batch target prediction (eq. 8);
- :mod:`.accounting`: bytes per message (§10).

Every function takes and returns plain :class:`~estimation.gaussian.InfoGaussian`
values, so a rejected message can never leave a receiver half-updated.
"""

from estimation.fusion.accounting import (
    full_matrix_floats,
    homogeneous_bytes,
    message_bytes,
    upper_triangle_floats,
)
from estimation.fusion.conservative import (
    ConservativeStep,
    conservative_marginalize,
    conservative_predict,
)
from estimation.fusion.hs_cf import (
    cf_update_on_ack,
    cf_update_on_receipt,
    common_variables,
    fuse_cf_message,
    prepare_cf_message,
)
from estimation.fusion.hs_ci import ci_weight, fuse_ci_message, prepare_ci_message
from estimation.fusion.messages import (
    FusionError,
    FusionMessage,
    MalformedMessageError,
    MessageDimensionError,
    MessageKind,
    MessageNonFiniteError,
    MessageNotPsdError,
    MessageNotSymmetricError,
    MessageRoutingError,
    MessageVariableError,
)
from estimation.fusion.prediction import predict_targets

__all__ = [
    "ConservativeStep",
    "FusionError",
    "FusionMessage",
    "MalformedMessageError",
    "MessageDimensionError",
    "MessageKind",
    "MessageNonFiniteError",
    "MessageNotPsdError",
    "MessageNotSymmetricError",
    "MessageRoutingError",
    "MessageVariableError",
    "cf_update_on_ack",
    "cf_update_on_receipt",
    "ci_weight",
    "common_variables",
    "conservative_marginalize",
    "conservative_predict",
    "full_matrix_floats",
    "fuse_cf_message",
    "fuse_ci_message",
    "homogeneous_bytes",
    "message_bytes",
    "predict_targets",
    "prepare_cf_message",
    "prepare_ci_message",
    "upper_triangle_floats",
]
