"""One error base for everything qpservo raises on purpose.

``except QPServoError`` catches every error a user can cause or a run can meet; each keeps
a standard base too (``ValueError`` for bad input, ``RuntimeError`` for a run that cannot
go on), so existing ``except ValueError`` code still works. The relations DSL is a
separate package that imports nothing of ours: its ``relations.RelationError`` (a
``ValueError``) is re-exported here, and :data:`ERRORS` catches both in one clause.

The hierarchy (each class lives beside the code that raises it)::

    QPServoError
      TaskError (ValueError)            qpservo.task.spec      a task file or Task is wrong
      PhaseError (ValueError)           qpservo.phases.machine a phase cannot be set up
      SegmentationError (ValueError)    qpservo.perception     an object is not found
      SemanticError (ValueError)        qpservo.perception     no semantic point on a mask
      SelectionError (ValueError)       qpservo.selectors      no valid selection
        LLMFailure                                             the LLM path gave up
      ReplyError (ValueError)           qpservo.selectors      a model reply is unusable
      ChatError (RuntimeError)          qpservo.selectors      the chat endpoint failed
      InfeasibleTick (RuntimeError)     qpservo.qp             a QP tick cannot hold its rows
      EpisodeAbort (RuntimeError)       qpservo.run            the loop cannot go on
      PortLost, SpeedExceeded,          qpservo.run.port_checks  the eye-in-hand loop's
        DepthDisagrees, YawUnresolved (RuntimeError)             safe stops
      BehindCamera (ValueError)         qpservo.model.camera   a point projects behind a camera
"""

from __future__ import annotations

from relations import RelationError


class QPServoError(Exception):
    """Base of every error qpservo raises on purpose."""


#: catch everything the library raises on purpose: ``except qpservo.errors.ERRORS:``
ERRORS: tuple[type[Exception], ...] = (QPServoError, RelationError)

__all__ = ["ERRORS", "QPServoError", "RelationError"]
