"""The harness's judgement of an answer.

Its parts: residuals, the acceptance rule, the solve record,
statistics, QP traces and their open-loop replay across backends.
"""
