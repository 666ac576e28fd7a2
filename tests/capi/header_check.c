/* The C header compiles as strict C99 and the error paths that need no
 * model work from C. Built and run by scripts/test-capi. */
#include <stdio.h>
#include <string.h>

#include "itertag.h"

static int failures = 0;

static void expect(int ok, const char* what) {
    if (!ok) {
        fprintf(stderr, "FAIL: %s (last error: %s)\n", what, itertag_last_error());
        ++failures;
    }
}

int main(int argc, char** argv) {
    ItertagModel* model = (ItertagModel*)1;
    ItertagResult* result = (ItertagResult*)1;
    char* json = (char*)1;
    ItertagModelInfo info;
    const char* missing = argc > 1 ? argv[1] : "/nonexistent/model";

    expect(strlen(itertag_version()) > 0, "version string");
    expect(itertag_model_open(NULL, &model) == ITERTAG_CODE_NULL_ARGUMENT, "NULL path");
    expect(model == NULL, "out_model cleared on failure");
    expect(strstr(itertag_last_error(), "path") != NULL, "message names the argument");
    expect(itertag_model_open(missing, NULL) == ITERTAG_CODE_NULL_ARGUMENT, "NULL out_model");
    expect(itertag_model_open(missing, &model) == ITERTAG_CODE_MODEL, "missing model");
    expect(strstr(itertag_last_error(), missing) != NULL, "message names the model path");
    expect(itertag_model_info(NULL, &info) == ITERTAG_CODE_NULL_ARGUMENT, "info of NULL");
    expect(itertag_detect(NULL, (const uint8_t*)"x", 1, 1, 1, &result) == ITERTAG_CODE_NULL_ARGUMENT,
           "detect with NULL model");
    expect(result == NULL, "out_result cleared on failure");
    expect(itertag_detect_file(NULL, "x.png", &result) == ITERTAG_CODE_NULL_ARGUMENT,
           "detect_file with NULL model");
    expect(itertag_result_json(NULL, NULL, &json) == ITERTAG_CODE_NULL_ARGUMENT, "json of NULL");
    expect(json == NULL, "out_json cleared on failure");
    itertag_model_free(NULL);
    itertag_result_free(NULL);
    itertag_string_free(NULL);
    if (failures == 0) printf("header_check: all C checks passed\n");
    return failures == 0 ? 0 : 1;
}
