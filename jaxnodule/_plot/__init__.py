"""TODO docstring."""

from ._dispersion import plot_dispersion as plot_dispersion
from ._dispersion import save_dispersion_figure as save_dispersion_figure
from ._figures import summarize_scene as summarize_scene
from ._kymograph import save_kymograph as save_kymograph
from ._plot import plot_configuration as plot_configuration
from ._plot import save_final_png as save_final_png
