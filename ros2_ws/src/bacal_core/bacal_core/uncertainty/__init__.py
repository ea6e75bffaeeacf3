"""Covariance with consider terms, the working-envelope mapping and the plan design tool."""
