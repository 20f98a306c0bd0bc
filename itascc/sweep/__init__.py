"""Monte Carlo validation of a task over randomized plants (``itascc sweep``): the sweep file
(``spec``), one sample (``sample``), the engines that run them (``engines``: a local process
pool, or Ray) and the report (``report``)."""
