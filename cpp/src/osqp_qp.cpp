// placeholder: filled by its issue
namespace lbmpc {}
